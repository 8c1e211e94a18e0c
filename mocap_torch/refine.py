"""Gradient steps through the differentiable scores: a frame's pose, and the subject's body shape.

The particle filter finds the basin; a few Adam steps (:class:`Adam`) on the
fused negative log score (:meth:`~mocap_torch.scores.Likelihood.objective`:
P, C and O with bilinear lookups) descend to the bottom of it (after Gall et
al., "Optimization and filtering for human motion capture", IJCV 2010). The
gradient comes from autograd, or, for a frame's poses on the CPU with the C
library, from central differences of its objective (nothing to compile). One
machinery serves both uses:

- :func:`refine_poses`: candidates ``(K, D)`` of one frame, batched, each
  moved within the joint limits (projected after every step), optionally
  tied to the previous frame's pose;
- :func:`fit_shape`: the body's segment lengths and girth together with the
  poses of a few frames spread over the first seconds, starting from the
  filter's estimates (:class:`~mocap_torch.body.BodyModel` ``shape``).

Steps are taken in units of each degree of freedom's largest change in one
frame (its speed / fps), so one step size fits metres and radians alike.
Silhouettes are smoothed (``blur`` px) for the gradients only: a binary
silhouette has a gradient within a pixel of its outline, a smoothed one a few
pixels out.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from ._checks import check_choice, check_positive
from .scores import FrameMaps, FrameStack, Likelihood
from .scores.likelihood import compile_function
from .scores import native

__all__ = ["RefineSettings", "REFINE_MODES", "refine_poses", "fit_shape", "girth_from_area", "smooth_silhouette", "ShapeFit", "Adam"]

REFINE_MODES = ("none", "estimate", "topk")


@dataclass(frozen=True)
class RefineSettings:
    """How a frame's estimate is refined.

    Attributes:
        mode: ``"none"``; ``"estimate"``: the frame's estimate; ``"topk"``: the
            ``k`` best particles, the best refined one becoming the estimate.
        steps: optimiser steps per frame.
        step_size: Adam's learning rate, in max per-frame steps of each degree of freedom.
        k: candidates refined with ``"topk"``.
        prior: weight of the tie to the previous frame's pose,
            ``prior * sum(((q - q_prev) / max_step) ** 2)`` (0: none).
        blur: standard deviation (px) of the silhouette smoothing for the gradients (0: the binary silhouette).
    """

    mode: str = "none"
    steps: int = 5
    step_size: float = 0.3
    k: int = 4
    prior: float = 0.0
    blur: float = 1.5

    def __post_init__(self) -> None:
        check_choice(self.mode, REFINE_MODES, "mode")
        check_positive(self.steps, "steps", integer=True)
        check_positive(self.step_size, "step_size")
        check_positive(self.k, "k", integer=True)
        for name in ("prior", "blur"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v >= 0 and math.isfinite(v)):
                raise ValueError(f"{name} must be >= 0, got {v!r}")


def smooth_silhouette(silhouette: torch.Tensor, sigma: float) -> torch.Tensor:
    """``silhouette (V, 1, H, W)`` blurred by a separable Gaussian of ``sigma`` px (itself when 0).

    On the CPU in float32 the C library of the lattice kernel blurs it
    (:func:`~mocap_torch.scores.native.blur_separable_native`, to float32 rounding the same, several
    times faster than torch's one-channel ``conv2d``); elsewhere, or without it, two ``conv2d``.
    """
    if sigma <= 0:
        return silhouette
    r = max(1, int(math.ceil(3 * sigma)))
    x = torch.arange(-r, r + 1, dtype=silhouette.dtype, device=silhouette.device)
    k = torch.exp(-0.5 * (x / sigma) ** 2)
    k = k / k.sum()
    if silhouette.device.type == "cpu" and silhouette.dtype == torch.float32 and not silhouette.requires_grad and native.available():
        return native.blur_separable_native(silhouette, k)
    return _blur_conv(silhouette, k, r)


def _blur_conv(silhouette: torch.Tensor, k: torch.Tensor, r: int) -> torch.Tensor:
    out = F.conv2d(F.pad(silhouette, (r, r, 0, 0), mode="replicate"), k.view(1, 1, 1, -1))
    return F.conv2d(F.pad(out, (0, 0, r, r), mode="replicate"), k.view(1, 1, -1, 1))


def _project(body, q: torch.Tensor) -> torch.Tensor:
    """Poses into the joint limits (the projection after each step)."""
    return body.clamp(q)


def _pose_loss(likelihood: Likelihood, q, maps: FrameMaps, silhouette, displacement, previous, unit, prior: float):
    """The refinement's objective ``(K,)``: the fused negative log score, plus the tie to the previous pose."""
    loss = likelihood.objective(q, maps, displacement=displacement, silhouette=silhouette)
    if prior > 0 and previous is not None:
        loss = loss + prior * (((q - previous) / unit) ** 2).sum(1)
    return loss


class Adam:
    """``torch.optim.Adam``'s update (its defaults: betas 0.9 and 0.999, eps 1e-8, no weight decay) of
    tensors in place, each with its learning rate, given their gradients. Written out because
    ``torch.optim``'s optimisers import dynamo at their construction (about 2 s of a run that compiles
    nothing, the CPU default); the same steps to float32 rounding (``tests/test_refine.py``)."""

    def __init__(self, params: list[tuple[torch.Tensor, float]], betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8):
        self.params = params
        self.betas, self.eps, self.t = betas, eps, 0
        self.m = [torch.zeros_like(p) for p, _ in params]
        self.v = [torch.zeros_like(p) for p, _ in params]

    @torch.no_grad()
    def step(self, grads=None) -> None:
        """One step; ``grads`` one per tensor (their ``.grad`` when None)."""
        (b1, b2), self.t = self.betas, self.t + 1
        for (p, lr), g, m, v in zip(self.params, grads if grads is not None else [p.grad for p, _ in self.params], self.m, self.v):
            m.mul_(b1).add_(g, alpha=1 - b1)
            v.mul_(b2).addcmul_(g, g, value=1 - b2)
            p.addcdiv_(m, (v / (1 - b2**self.t)).sqrt().add_(self.eps), value=-lr / (1 - b1**self.t))


_COMPILED: dict = {}


def _loss_function(compiled: bool):
    """:func:`_pose_loss`, through ``torch.compile`` (forward and backward) when asked; eager if compiling fails.

    Its C++ kernels are compiled single-threaded (``cpp.threads``): compiled for two
    threads or more, inductor's backward kernels of this objective corrupted the heap
    (torch 2.13 on CPU: an abort on the first step, ``tests/test_refine.py``). The
    refinement's candidates are few, so its kernels gain little from threads.
    """
    if not compiled:
        return _pose_loss
    fn = _COMPILED.get("pose")
    if fn is None:
        fn = _COMPILED["pose"] = compile_function(_pose_loss, dynamic=False, options={"cpp.threads": 1})
    return fn


def refine_poses(
    likelihood: Likelihood,
    q0: torch.Tensor,
    maps: FrameMaps,
    unit: torch.Tensor,
    settings: RefineSettings,
    previous: torch.Tensor | None = None,
    displacement: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Refine candidate poses ``(K, D)`` of one frame; returns ``(poses (K, D), objective (K,))``.

    Args:
        unit: ``(D,)`` the step unit of each degree of freedom (its max change in one frame).
        previous: ``(D,)`` the previous frame's pose, for ``settings.prior``.
        displacement: the orientation pseudo-observation's displacement (O).

    A candidate keeps its starting pose where the steps did not lower its
    objective (on the frame's own silhouette, not the smoothed one). With a
    compiled likelihood, the objective and its gradient are compiled too.
    """
    body = likelihood.body
    sil = smooth_silhouette(maps.silhouette, settings.blur)
    q0 = q0.detach()
    if displacement is None:  # O is 0 either way; one compiled graph for both
        displacement = q0.new_zeros(2)
    args = (displacement, previous, unit, float(settings.prior))
    if _differences(likelihood, q0):
        return _refine_by_differences(likelihood, q0, maps, sil, unit, args, settings)
    u = torch.zeros_like(q0, requires_grad=True)
    opt = Adam([(u, settings.step_size)])
    loss_fn = _loss_function(likelihood.compiled)
    with torch.enable_grad():
        for _ in range(settings.steps):
            u.grad = None
            q = q0 + u * unit
            try:
                loss = loss_fn(likelihood, q, maps, sil, *args)
            except Exception as e:  # a compile error surfaces at the first call: go on eager (an eager error is raised)
                if loss_fn is _pose_loss:
                    raise
                warnings.warn(f"torch.compile of the refinement failed ({type(e).__name__}: {e}); it runs eager")
                _COMPILED["pose"] = loss_fn = _pose_loss
                loss = loss_fn(likelihood, q, maps, sil, *args)
            loss.sum().backward()
            opt.step()
            with torch.no_grad():  # back into the joint limits
                u.copy_((_project(body, q0 + u * unit) - q0) / unit)
    with torch.no_grad():
        q = _project(body, q0 + u * unit)
    # judged in grad mode, as the steps are, so that one compiled graph serves both (each graph costs
    # a second or two of tracing at every start); the gradient is not taken
    zero = torch.zeros_like(q0, requires_grad=True)
    with torch.enable_grad():
        before, after = (loss_fn(likelihood, x + zero * unit, maps, maps.silhouette, *args).detach() for x in (q0, q))
    with torch.no_grad():
        better = after < before
        return torch.where(better[:, None], q, q0), torch.where(better, after, before)


# the central differences' step, in units of each degree of freedom's max change in one frame (a third of
# Adam's usual step, 0.3): on sequenceB_1's frame, near its pose, their gradient pointed where autograd's does
# (cosine 0.87-1.0 over 12 poses); at a tenth of this, 0.54-1.0, lattice points passing into other parts
# (steps in the objective) outweighing its slope
DIFFERENCE_STEP = 0.1


def _differences(likelihood: Likelihood, q: torch.Tensor) -> bool:
    """Whether :func:`refine_poses` takes its gradients by central differences of the C library's objective
    (CPU float32 with ``likelihood.native``) instead of autograd through the tensor path."""
    with torch.no_grad():
        return likelihood.native and native.supports_poses(likelihood.body, q)


@torch.no_grad()
def _refine_by_differences(likelihood: Likelihood, q0, maps, sil, unit, args, settings: RefineSettings):
    """:func:`refine_poses` on the CPU with the C library: the same Adam steps, each gradient
    ``(f(q + h e_d) - f(q - h e_d)) / 2h`` of the objective (``h``: :data:`DIFFERENCE_STEP` units),
    every candidate's ``2 D`` neighbours scored in one call. Nothing is traced or compiled; the objective
    is the tensor path's to float32 rounding (bilinear lookups, the same smoothed silhouette), and the
    differences also see what autograd treats as constant (a lattice point passing into another part)."""
    body = likelihood.body
    K, D = q0.shape
    h = DIFFERENCE_STEP * unit.to(q0.dtype)
    offsets = torch.cat([torch.diag(h), -torch.diag(h)])  # (2D, D)
    u = torch.zeros_like(q0)
    opt = Adam([(u, settings.step_size)])
    for _ in range(settings.steps):
        q = q0 + u * unit
        f = _pose_loss(likelihood, (q[:, None, :] + offsets).reshape(-1, D), maps, sil, *args).view(K, 2, D)
        opt.step([(f[:, 0] - f[:, 1]) / (2 * h) * unit])  # d objective / du, (K, D)
        u.copy_((_project(body, q0 + u * unit) - q0) / unit)  # back into the joint limits
    q = _project(body, q0 + u * unit)
    before, after = _pose_loss(likelihood, torch.cat([q0, q]), maps, maps.silhouette, *args).view(2, K)
    better = after < before
    return torch.where(better[:, None], q, q0), torch.where(better, after, before)


@dataclass
class ShapeFit:
    """The result of :func:`fit_shape`.

    Attributes:
        shape: ``{segment: factor}`` for :meth:`~mocap_torch.body.BodyModel.set_shape`.
        poses: ``(F, D)`` the frames' refined poses.
        objective: the fitted objective (per frame, plus the prior) before and after.
        lengths: the segment lengths (m) of the fitted shape (:meth:`~mocap_torch.body.BodyModel.segment_lengths`).
        frames: the capture frames fitted (set by the caller that knows them).
        height: the body's size before the fit (set by :meth:`~mocap_torch.tracker.Tracker.calibrate_shape`):
            ``given_m`` (its stature as given), ``measured_m`` (the silhouettes' height, or None)
            and ``scaled`` (the factor applied to every length, 1 when none).
        girth: the body's girth from the silhouettes' area before the fit (set by
            :meth:`~mocap_torch.tracker.Tracker.calibrate_shape` with ``girth="area"``): ``given``
            (its girth factor before), ``measured`` (after; None where not measured) and ``area_ratio``
            (the model's area over the silhouettes' at the given girth). Empty when not asked.
    """

    shape: dict
    poses: torch.Tensor
    objective: tuple[float, float]
    lengths: dict
    frames: tuple = ()
    height: dict = dataclasses.field(default_factory=dict)
    girth: dict = dataclasses.field(default_factory=dict)


@torch.no_grad()
def girth_from_area(
    likelihood: Likelihood,
    poses: torch.Tensor,
    maps: list[FrameMaps],
    min_area: float = 50.0,
    iterations: int = 4,
    bounds: tuple[float, float] = (0.6, 1.6),
    lattice: tuple[int, int, int] = (10, 7, 10),
) -> tuple[float | None, float | None]:
    """The body's girth factor at which the model covers as many pixels as the silhouettes do at ``poses``.

    Per frame, the model's area (the union of its parts, hidden points left out, read on
    :func:`fit_shape`'s finer ``lattice``) over the silhouettes', summed over the cameras that see
    the subject (more than ``min_area`` pixels; two at least); the median frame's ratio decides.
    An area is nearly linear in the girth and changes little with the pose, so each of
    ``iterations`` steps divides the girth by that ratio, within ``bounds`` (factors of the
    table's). On the tracker's coarser lattice an inner point's whole cell counts, and the
    girths of full-body subjects drawn at 0.8 and 1.3 (as ``tests/test_shape.py`` draws them) came
    out 0.74 and 1.33; on this one 0.79 and 1.28.

    Returns ``(girth, ratio)``: ``ratio`` at the body's girth as it was; ``(None, None)`` with fewer
    than three such frames. The body keeps its girth.
    """
    body = likelihood.body
    given = body.shape["girth"]
    likelihood = Likelihood(body, dataclasses.replace(likelihood.settings, n_along=lattice[0], n_across=lattice[1], n_outline=lattice[2]))

    def ratio() -> float | None:
        r = []
        for q, m in zip(poses, maps):
            seen = m.seen(min_area).reshape(-1)
            if int(seen.sum()) < 2:
                continue
            area = likelihood.overlap(q[None].to(body.dtype), m).area.reshape(-1)
            r.append(float(area[seen].sum() / m.silhouette_area.reshape(-1)[seen].to(area.dtype).sum()))
        return sorted(r)[len(r) // 2] if len(r) >= 3 else None

    try:
        first = r = ratio()
        if r is None or not (math.isfinite(r) and r > 0):
            return None, None
        g = given
        for _ in range(iterations):
            if abs(r - 1.0) < 0.01:
                break
            g = min(max(g / r, bounds[0]), bounds[1])
            body.set_shape({**body.shape, "girth": g})
            r = ratio()
            if r is None or not (math.isfinite(r) and r > 0):
                return None, first
        return g, first
    finally:
        body.set_shape({**body.shape, "girth": given})


def _stature(body, shape: torch.Tensor) -> float:
    """The body's stature (m) standing straight in ``shape``: soles to the top of the head, as :meth:`~mocap_torch.body.BodyModel.stature`."""
    kin = body.forward(torch.zeros(1, body.D, dtype=body.dtype, device=body.device), shape=shape)
    z, r = kin.axes[0, :, :, 2], kin.radii
    return float((z + r).max() - (z - r).min())


def _stature_kept(body, base: torch.Tensor, member: torch.Tensor, t: int, eps: float = 1e-3) -> torch.Tensor:
    """``member`` with column ``t`` set, for each group without segment ``t``, to minus the group's change of the
    body's stature over ``t``'s (per unit of the log factor, by a difference of ``eps`` at the shape ``base``):
    the stature kept to first order."""
    member = member.clone()
    s0 = _stature(body, base)
    d_t = (_stature(body, base * torch.exp(eps * torch.nn.functional.one_hot(torch.tensor(t), len(base)).to(base))) - s0) / eps
    for g in range(member.shape[0]):
        if member[g, t] == 0 and d_t > 1e-6:
            member[g, t] = -((_stature(body, base * torch.exp(eps * member[g])) - s0) / eps) / d_t
    return member


def fit_shape(
    likelihood: Likelihood,
    poses: torch.Tensor,
    maps: list[FrameMaps],
    unit: torch.Tensor,
    steps: int = 40,
    step_size: float = 0.05,
    pose_step_size: float = 0.3,
    blur: float = 0.0,
    spread: float = 0.2,
    groups=(("thigh", "shin"),),
    trade: str | None = None,
    p_form: str = "xor",
    prior: float = 0.2,
    lattice: tuple[int, int, int] = (10, 7, 10),
) -> ShapeFit:
    """The body's proportions that best explain several frames, fitted together with their poses.

    The factors are ``exp(v)``, one ``v`` per group of ``groups`` (the
    segments of a group share it; the others keep their factor: on the
    accuracy suite a fit of the arms made their lengths worse than the
    table's, 4.9 and 6.1 cm off against 2.3 and 3.0, the legs better), bounded to
    ``log(1 +- spread)`` around the body's current shape, optimised by Adam (``step_size``) on
    the objective averaged over the frames plus ``prior * sum((v / 0.1) ** 2)``
    (people vary by about 10 % around the table), while each frame's pose
    moves (``pose_step_size`` in units of ``unit``) within the joint limits.

    ``trade`` names a segment outside the groups whose factor moves against
    theirs so that the body's stature (soles to the top of the head) stays as
    it is, to first order: each group's ``v`` also scales ``trade`` by
    ``exp(-c v)``, ``c`` the stature's change per unit of the group's ``v``
    over its change per unit of ``trade``'s. The stature is what the
    silhouettes measure well (the top of the visual hull); where the hips sit
    in it they do not, and a fit of the legs alone moved the pelvis with them
    (see the README).

    P takes the ``p_form`` ``"xor"`` (the mismatched pixels) here: the
    paper's ``I / (N + 1)`` grows without bound as ``N`` shrinks in a camera
    that sees little of the subject, which a fit of the body's size exploits
    (it drove every girth to its bound in our trials).

    The overlap is read on a finer ``lattice`` (``n_along, n_across,
    n_outline``) than the tracker's: an inner point counts its whole cell, so
    a part can grow wider than the silhouette unnoticed until its outermost
    points leave it (at 3 points across, 1.5 times too wide; at 7, 1.17).

    Args:
        poses: ``(F, D)`` starting poses (the filter's estimates of those frames).
        maps: the ``F`` frames' maps.
    """
    body = likelihood.body
    likelihood = Likelihood(body, dataclasses.replace(likelihood.settings, n_along=lattice[0], n_across=lattice[1], n_outline=lattice[2]))
    names = body.shape_names
    # each group of segments shares one factor; segments in no group keep theirs
    member = torch.zeros(len(groups), len(names), dtype=body.dtype, device=body.device)
    for g, group in enumerate(groups):
        for n in group:
            if n in names:
                member[g, names.index(n)] = 1.0
    base = torch.tensor([body.shape[n] for n in names], dtype=body.dtype, device=body.device)
    if trade is not None:
        if trade not in names:
            raise ValueError(f"trade: {trade!r} is not a segment of the {body.name} model ({', '.join(names)})")
        member = _stature_kept(body, base, member, names.index(trade))
    lo, hi = math.log(1 - spread), math.log(1 + spread)
    v = torch.zeros(len(groups), dtype=body.dtype, device=body.device, requires_grad=True)
    q0 = poses.detach().to(body.dtype)
    u = torch.zeros_like(q0, requires_grad=True)
    opt = Adam([(v, step_size), (u, pose_step_size)])
    # the frames stacked once for every step (the smoothed silhouettes for the gradients, the frames' own to judge)
    frames = {False: FrameStack.of(maps), True: FrameStack.of(maps, [smooth_silhouette(m.silhouette, blur) for m in maps])}

    def total(shape, q, smoothed, v):
        data = likelihood.frames_objective(q, frames[smoothed], shape=shape, p_form=p_form).sum()
        return data / len(maps) + prior * ((v / 0.1) ** 2).sum()

    with torch.no_grad():
        start = float(total(base, q0, False, torch.zeros_like(v)))
    with torch.enable_grad():
        for _ in range(steps):
            v.grad = u.grad = None
            shape = base * torch.exp(v @ member)
            total(shape, _project(body, q0 + u * unit), True, v).backward()
            opt.step()
            with torch.no_grad():
                v.clamp_(lo, hi)
                u.copy_((_project(body, q0 + u * unit) - q0) / unit)
    with torch.no_grad():
        shape = base * torch.exp(v @ member)
        q = _project(body, q0 + u * unit)
        end = float(total(shape, q, False, v))
        if end >= start:  # no better than where it started: keep the body as it was
            shape, q, end = base, q0, start
        fitted = {n: float(x) for n, x in zip(names, shape.tolist())}
        return ShapeFit(fitted, q, (start, end), body.segment_lengths(shape))
