"""The factored particle filter over the body's kinematic tree, and its initialisation.

Each frame walks the factor tree of the body model (torso first, then its
children, in tree order). For each factor it diffuses only that factor's
degrees of freedom (static or adaptive diffusion), clamps every particle into
the joint limits and weights the particles with the partial-body likelihood:
the parts placed so far plus this factor's (O only for the torso). The
frame's estimate comes from the final particles: their weighted mean or the
best one, then refined by gradient steps. Because silhouettes look much alike
from the front and the back, a frame may be filtered from more than one
hypothesis, the search's headings at a (re)initialisation and the particles
turned around while walking, and the best refined estimate kept.

The model side (body, likelihood) is kept apart from this algorithm: the
filter calls ``likelihood(q, maps, parts=..., displacement=...,
use_orientation=...)`` for the weights and ``likelihood.pixel`` for the fit
and the search, and the body's ``factors``, ``clamp``, ``max_step``,
``stances``, ``standing_height``, ``legs`` and ``reach``; the floor area comes from the cameras,
the leg candidates' targets from the silhouettes' visual hull (:mod:`mocap_torch.observe.hull`).
Its settings are a frozen :class:`FilterSettings`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time
from dataclasses import dataclass, field

import torch

from .._checks import check_choice, check_positive
from ..body import BodyModel
from ..cameras import floor_bounds
from ..observe.hull import hull_points
from ..refine import RefineSettings, refine_poses
from ..scores import FrameMaps, Likelihood, native
from .diffusion import lattice
from .resampling import Weights

__all__ = ["FactoredFilter", "FilterSettings", "FrameResult", "initialise_pose", "initial_poses", "ESTIMATES", "PREDICTIONS", "ROOT_PARTS", "STARTS"]

ESTIMATES = ("mean", "best")
PREDICTIONS = ("none", "velocity", "translation")
ROOT_PARTS = ("whole", "own")
STARTS = ("search", "backward")
TURN_JUDGES = ("scores", "both")


@dataclass(frozen=True)
class FilterSettings:
    """The factored filter's settings (what :class:`FactoredFilter` does besides diffusing).

    Attributes:
        estimate: ``"mean"`` (weighted mean, circular for the heading) or ``"best"``.
        orientation_lag: m, frames between the outputs whose displacement feeds O.
        predict: ``"none"`` (random walk, as the paper), ``"velocity"``
            (before diffusion every particle moves on by the estimate's last
            change times ``predict_gain``, capped at the max step) or
            ``"translation"``, the default (the same for the root's horizontal
            position alone, ``tx`` and ``ty``). On the accuracy suite the
            random walk's pelvis trailed the subject in the start pass's way
            back (as close to the truth one frame later as at its own frame,
            where the limbs were closest at theirs); predicting every degree of
            freedom made the swinging limbs overshoot (see the README, "Accuracy").
        predict_gain: see ``predict``.
        turn_speed: with O selected, a subject moving faster than this (m/s)
            while facing more than 120 degrees away from the direction of travel
            is turned around (front/back confusion).
        lost_fit: below this fit for ``lost_frames`` frames, with at least two
            cameras seeing the subject, the subject is searched for anew.
        lost_frames: see ``lost_fit``.
        min_silhouette: a camera sees the subject when its silhouette has more
            pixels than this.
        init_grid: the floor grid step of the search for the subject (m).
        init_passes: how many times the factor tree is walked on the frame of a
            (re)initialisation, to fit the limbs from the stance the search found.
        root_parts: what weights the torso factor: ``"own"`` (the torso's own
            parts, strictly factored) or ``"whole"`` (the whole body, the limbs
            at the angles they had: they pin the torso's height and heading).
            The wide passes after a (re)initialisation always use the whole
            body: the torso alone cannot tell its height.
        limb_search: at each limb's root factor (a child of the torso's), this many
            candidates join the particles: particles whose whole limb (the root
            factor's degrees of freedom and its descendants') is drawn anew over
            the joint limits, so that a lost limb is searched for again on its own;
            the set is weighted together and resampling keeps the best (0: none;
            the default 64 lowered the accuracy suite's errors, see the README).
        hull_search: at each leg's root factor (a child of the torso's whose limb carries an
            ankle), this many candidates join the particles too: particles whose ankle is put, by
            inverse kinematics (:meth:`~mocap_torch.body.BodyModel.reach`), at a point drawn from
            the frame's visual hull near the floor (:func:`~mocap_torch.observe.hull.hull_points`,
            below 0.58 m, within 0.75 m of the particles' mean place). The hull holds the feet
            wherever two cameras see them, so a lost leg is searched for where the images put a
            foot, not only over the whole of its joint limits (0: none). The ``paper8`` config
            sets 0: its legs' two degrees of freedom each are covered by ``limb_search``, and
            the candidates made its scenes of the accuracy suite worse (see the README).
        limb_parts: what weights a limb's root factor: ``"own"`` (the parts placed
            so far, strictly factored) or ``"whole"`` (with the rest of the limb at
            the angles it had, as ``root_parts`` does for the torso); with
            ``limb_search`` the whole limb always.
        init_turns: on the frame of a (re)initialisation, the search's best poses facing a
            quarter turn left, a half turn and a quarter turn right of its best are walked and
            refined too, and the best of the four kept (:func:`initial_poses`). Silhouettes look
            much alike from the front and the back: a subject found facing the wrong way stayed
            so for seconds (see the README).
        turn_every: every this many frames while the subject moves forwards or backwards
            (faster than ``turn_speed``, within 45 degrees of its front-back axis, with O; always
            without O), and whenever O's rule above fires, the frame is also
            filtered from the particles turned around (:meth:`~mocap_torch.body.BodyModel.turned_around`:
            180 degrees about the vertical, the limbs exchanged), and the turned set is kept when
            its estimate explains the frame better by more than ``turn_margin`` (the fused log
            score, P, C and O, of the estimates as refined; and see ``turn_judge``). 0: never, and O's rule turns
            outright. Tested during side steps too, it raised their errors (see the README).
        turn_margin: see ``turn_every`` and ``search_every``.
        turn_judge: how the turned set of ``turn_every`` (and a periodic search's) is judged:
            ``"scores"``, by the fused score alone (P, C and O); ``"both"``, the default, by it and
            by the images' terms without O (P and C, with K where selected): the later set must
            not explain the images worse by ``turn_margin`` either. O's premise, people walk
            forwards, fails where they step backwards: on the accuracy suite a subject starting
            to walk stepped backwards, and the set O turned around won on the fused score while
            the model's overlap with the silhouettes fell (see the README).
        turn_persist: O's rule and the periodic test above act only once their condition (facing away
            from the travel; moving along the front-back axis) has held this many frames in a row:
            a side step read through the estimate's jitter looks like a step backwards for a frame
            or two, and O then turned a subject facing the right way around (see the README).
            1: at once, as before.
        search_every: every this many frames (0: never), with at least two cameras seeing the
            subject, the frame is also filtered from a search for the subject anew (the search of a
            re-initialisation, its best pose walked ``init_passes`` times), and that set is kept when
            its estimate explains the frame better by more than ``turn_margin`` (as a turned set is);
            the frame is then a re-initialisation. A tracker locked on a wrong pose (40 cm off, the
            truth's pose scoring 9-18 log units higher) otherwise stays there until its fit drops
            below ``lost_fit``.
        start: how the tracking of a capture starts where its first seconds are tracked before the
            run: ``body.shape=auto`` (:meth:`~mocap_torch.tracker.Tracker.calibrate_shape`, with the
            shape fit) or a ``body_shape.json`` (:meth:`~mocap_torch.tracker.Tracker.start_pass`, without);
            ``body.shape=none`` starts with a search:
            ``"search"`` (its first frame searched for anew) or ``"backward"`` (the particles at
            the end of that pass tracked back, frame by frame, to the first frame; the estimate
            there takes the search's place at the first frame, walked as the search's pose is).
            A subject's facing is clearest once they walk, and the search's pick at a still
            start is close to a coin toss. ``backward`` is the default: over two draws of the
            accuracy suite it lowered the full body's MPJPE from 180 to 163 mm (and 146 to 139
            on paper8's scenes), see the README.
        ensemble: how many filters track side by side (:class:`~mocap_torch.tracker.Tracker`), each from
            the same start with its own random draws and its own particles, on the same maps; each
            frame's output is the estimate of the one that fits the silhouettes best (its ``fit``).
            Runs of one capture with different seeds differ by tens of mm (the filter is chaotic),
            and the fit tells the better draw more often than not (see the README). Each filter
            costs its own filtering and refinement. 1: one filter, as the paper.
        refine, refine_steps, refine_step_size, refine_k, refine_prior, refine_blur:
            gradient refinement of the frame's estimate (:class:`~mocap_torch.refine.RefineSettings`:
            ``mode``, ``steps``, ``step_size``, ``k``, ``prior``, ``blur``). On by default
            (``"estimate"``): on the accuracy suite it lowered the errors more than
            anything else, at about 20 ms a frame (see the README).
    """

    estimate: str = "mean"
    orientation_lag: int = 5
    predict: str = "translation"
    predict_gain: float = 0.8
    turn_speed: float = 0.3
    lost_fit: float = 0.2
    lost_frames: int = 10
    min_silhouette: float = 50.0
    init_grid: float = 0.1
    init_passes: int = 5
    root_parts: str = "whole"
    limb_search: int = 64
    hull_search: int = 32
    limb_parts: str = "own"
    init_turns: bool = True
    turn_every: int = 10
    turn_margin: float = 5.0
    turn_judge: str = "both"
    turn_persist: int = 3
    search_every: int = 0
    start: str = "backward"
    ensemble: int = 1
    refine: str = "estimate"
    refine_steps: int = RefineSettings.steps  # the refinement's own defaults, stated there
    refine_step_size: float = RefineSettings.step_size
    refine_k: int = RefineSettings.k
    refine_prior: float = RefineSettings.prior
    refine_blur: float = RefineSettings.blur

    @property
    def refinement(self) -> RefineSettings:
        return RefineSettings(self.refine, self.refine_steps, self.refine_step_size, self.refine_k, self.refine_prior, self.refine_blur)

    def __post_init__(self) -> None:
        try:
            self.refinement
        except ValueError as e:  # RefineSettings names its fields without the prefix
            raise ValueError(f"refine{'' if str(e).startswith('mode') else '_'}{str(e).removeprefix('mode')}") from None
        check_choice(self.estimate, ESTIMATES, "estimate")
        check_choice(self.predict, PREDICTIONS, "predict")
        check_choice(self.root_parts, ROOT_PARTS, "root_parts")
        check_choice(self.limb_parts, ROOT_PARTS, "limb_parts")
        check_choice(self.start, STARTS, "start")
        check_choice(self.turn_judge, TURN_JUDGES, "turn_judge")
        for k in ("limb_search", "hull_search", "turn_every", "search_every"):
            v = getattr(self, k)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 0):
                raise ValueError(f"{k} must be an integer >= 0, got {v!r}")
        for k in ("orientation_lag", "lost_frames", "init_passes", "ensemble", "turn_persist"):
            check_positive(getattr(self, k), k, integer=True)
        for k in ("turn_speed", "init_grid"):
            check_positive(getattr(self, k), k)
        for k in ("predict_gain", "lost_fit", "min_silhouette", "turn_margin"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and v >= 0 and math.isfinite(v)):
                raise ValueError(f"{k} must be >= 0, got {v!r}")


@dataclass
class FrameResult:
    """What one filter step returns.

    Attributes:
        pose: the estimate ``(D,)``.
        fit: intersection over union of the estimate's projection and the
            silhouettes, averaged over the cameras that see the subject (0..1).
        ess: effective sample size of the final weights.
        reinitialised: the subject was searched for anew this frame.
        turned: the particles were turned around (front/back confusion).
        seen: the number of cameras with a usable silhouette.
        timings: seconds spent per stage this frame.
    """

    pose: torch.Tensor
    fit: float
    ess: float
    reinitialised: bool = False
    turned: bool = False
    seen: int = 0
    timings: dict = field(default_factory=dict)


def _circular_mean(angles: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    return torch.atan2((w * torch.sin(angles)).sum(), (w * torch.cos(angles)).sum())


@torch.no_grad()
def initialise_pose(
    body: BodyModel,
    likelihood: Likelihood,
    maps: FrameMaps,
    bounds: tuple[float, float, float, float],
    grid_step: float = 0.1,
    headings: int = 24,
    chunk: int = 8192,
) -> tuple[torch.Tensor, float]:
    """Find the subject without ground truth: ``(pose (D,), fit)``.

    1. Position: standing poses on a floor grid; the point whose body column
       best explains all cameras' silhouettes (sum over cameras of P) wins,
       then a finer grid around it.
    2. Heading and stance: headings all around times a few leg
       configurations, scored with the full likelihood's P and C.
    """
    pose = initial_poses(body, likelihood, maps, bounds, grid_step, headings, chunk)[0]
    return pose, _fit(likelihood, pose, maps)


@torch.no_grad()
def initial_poses(
    body: BodyModel,
    likelihood: Likelihood,
    maps: FrameMaps,
    bounds: tuple[float, float, float, float],
    grid_step: float = 0.1,
    headings: int = 24,
    chunk: int = 8192,
    turns: bool = False,
) -> torch.Tensor:
    """The search of :func:`initialise_pose`: its best pose, and with ``turns`` also the best
    of the candidates facing a quarter turn left, a half turn and a quarter turn right of it
    (each within 45 degrees), ``(1 or 4, D)``, best first.

    Silhouettes look much alike from the front and the back, and a subject seen
    from the side by few cameras much alike facing either way across: the
    filter walks each of these and keeps the one that explains the frame best.
    """
    dev, dt = maps.silhouette.device, maps.silhouette.dtype
    x0, x1, y0, y1 = bounds

    def p_score(q):
        # P of the whole body (the weights' own: union of the parts, points behind known obstacles left out), summed over cameras
        return torch.cat([likelihood.pixel(c, maps).sum(1) for c in q.split(chunk)])

    def grid(xa, xb, ya, yb, step):
        xs = torch.arange(xa, xb + 1e-9, step, dtype=dt, device=dev)
        ys = torch.arange(ya, yb + 1e-9, step, dtype=dt, device=dev)
        X, Y = torch.meshgrid(xs, ys, indexing="ij")
        return X.reshape(-1), Y.reshape(-1)

    X, Y = grid(x0, x1, y0, y1, grid_step)
    q = body.zero_pose(X.numel()).to(dt)
    tx, ty, tz = body.position_dofs
    q[:, tx], q[:, ty] = X, Y
    s = p_score(q)
    best = int(s.argmax())
    bx, by = float(X[best]), float(Y[best])
    X, Y = grid(bx - grid_step, bx + grid_step, by - grid_step, by + grid_step, grid_step / 4)
    q = body.zero_pose(X.numel()).to(dt)
    q[:, tx], q[:, ty] = X, Y
    s = p_score(q)
    best = int(s.argmax())
    bx, by = float(X[best]), float(Y[best])

    # heading x stance x height
    stances = body.stances()
    hs = torch.arange(headings, dtype=dt, device=dev) * (2 * math.pi / headings) - math.pi
    heights = torch.tensor([0.92, 0.96, 1.0], dtype=dt, device=dev) * body.standing_height
    n = hs.numel() * stances.shape[0] * heights.numel()
    q = body.zero_pose(n).to(dt)
    H, S, Z = torch.meshgrid(torch.arange(hs.numel()), torch.arange(stances.shape[0]), torch.arange(heights.numel()), indexing="ij")
    q += stances[S.reshape(-1)]
    q[:, body.heading_dof] = hs[H.reshape(-1)]
    q[:, tz] = heights[Z.reshape(-1)]
    q[:, tx], q[:, ty] = bx, by
    q = body.clamp(q)
    scores = likelihood.scores(q, maps, use_orientation=False)
    total = torch.zeros(n, dtype=dt, device=dev)
    for name, v in scores.items():
        v = v if v.ndim == 2 else v[:, None]
        # rank-free combination: scores standardised over the candidates, per camera
        z = (v - v.mean(0)) / v.std(0).clamp_min(1e-6)
        total = total + z.sum(1)
    best = int(total.argmax())
    if not turns:
        return q[best][None]
    h = q[:, body.heading_dof]
    picks = [best]
    for turn in (0.5 * math.pi, math.pi, -0.5 * math.pi):
        near = torch.cos(h - h[best] - turn) > math.cos(math.pi / 4) - 1e-6  # within 45 degrees of that turn
        picks.append(int(torch.where(near, total, torch.full_like(total, -math.inf)).argmax()))
    return q[picks]


def _fit(likelihood: Likelihood, pose: torch.Tensor, maps: FrameMaps, min_area: float = 20.0) -> float:
    """Intersection over union of the pose ``(D,)`` and the silhouettes, averaged over the cameras that see the subject.

    The same overlap as the weights' P (the union of the parts, points behind
    known obstacles left out, as the likelihood's settings say).
    """
    p = likelihood.pixel(pose[None], maps, iou=True)[0]
    ok = maps.seen(min_area)
    return float(p[ok].mean()) if bool(ok.any()) else 0.0


class FactoredFilter:
    """Factored particle filter with a named diffusion strategy.

    Args:
        body: the body model (factor tree, limits, speeds).
        likelihood: the fused likelihood.
        diffusion: an :class:`~mocap_torch.filter.diffusion.AdaptiveDiffusion` or
            :class:`~mocap_torch.filter.diffusion.StaticDiffusion`.
        fps: the capture's frame rate (max steps are speeds / fps).
        settings: a :class:`FilterSettings` (defaults when None); keyword
            ``overrides`` replace its fields, e.g. ``FactoredFilter(..., lost_frames=3)``.
        seed: seed of the filter's own random generator.
    """

    def __init__(self, body: BodyModel, likelihood: Likelihood, diffusion, fps: float, settings: FilterSettings | None = None, *, seed: int = 0, **overrides):
        if not fps > 0:
            raise ValueError(f"fps must be > 0, got {fps}")
        settings = settings if settings is not None else FilterSettings()
        self.settings = dataclasses.replace(settings, **overrides) if overrides else settings
        self.body, self.likelihood, self.diffusion = body, likelihood, diffusion
        self.fps = float(fps)
        self.generator = torch.Generator(device=body.device)
        self.generator.manual_seed(int(seed))
        # the search hypothesis' own draws (search_every): the filter's stream is the same whether or not it is
        # tested, so a run with it follows the run without it until the search's set first wins
        self._search_generator = torch.Generator(device=body.device)
        self._search_generator.manual_seed(int(seed) + 104729)
        self.step_size = body.max_step(self.fps)
        self._legs = body.legs() if self.settings.hull_search else {}  # leg factor -> (ankle joint, its chain's dofs)
        self._feet_kept = None  # (maps, place, points): the last frame's hull near the floor
        self._ankle_z: dict[int, float] = {}  # ankle joint -> its height standing (_feet)
        self.particles: torch.Tensor | None = None
        self.log_w: torch.Tensor | None = None
        self.history: list[torch.Tensor] = []  # past estimates (D,)
        self.stages: list[tuple[int, torch.Tensor, torch.Tensor]] = []  # last frame's last pass: (factor, particles, log weights) per weighting
        self._low_fit = 0
        self._since_turn = 0  # frames since the last turned hypothesis (turn_every)
        self._away_for = self._along_for = 0  # frames in a row facing away from the travel, moving along the front-back axis (turn_persist)
        self._since_search = 0  # frames since the last search hypothesis (search_every)
        self.backward = False  # frames come in reverse order (Tracker.calibrate_shape): O's displacement is turned round
        self.start_pose: torch.Tensor | None = None  # a pose that takes the next search's place (forget)

    # ------------------------------------------------------------ state
    @contextlib.contextmanager
    def at_rate(self, fps: float):
        """Frames come at ``fps`` for a while (a pass over every k-th frame of the capture): the
        steps (:meth:`~mocap_torch.body.BodyModel.max_step`) and O's speeds follow it; restored after."""
        if not fps > 0:
            raise ValueError(f"fps must be > 0, got {fps}")
        kept = self.fps, self.step_size
        self.fps, self.step_size = float(fps), self.body.max_step(float(fps))
        try:
            yield self
        finally:
            self.fps, self.step_size = kept

    def state(self) -> dict:
        """What the next :meth:`step` starts from (particles, weights, past estimates, counters), for
        :meth:`restore`; the random streams are not part of it and go on."""
        keys = ("particles", "log_w", "stages", "start_pose", "_low_fit", "_since_turn", "_since_search", "_away_for", "_along_for", "backward")
        return {"history": list(self.history), **{k: getattr(self, k) for k in keys}}

    def restore(self, state: dict) -> None:
        """Go on from a :meth:`state` (of this filter or another of the same body): the next :meth:`step`
        starts where the one after it would have. The hull's feet are found anew."""
        for k, v in state.items():
            setattr(self, k, list(v) if k == "history" else v)
        self._feet_kept = None

    def reset(self, pose: torch.Tensor) -> None:
        """Start from ``pose (D,)``: every particle there, equal weights."""
        self.particles, self.log_w = self._set_at(pose)

    def _set_at(self, pose: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """A particle set at ``pose (D,)``: every particle there, equal (zero) log weights."""
        n = self.diffusion.count
        q = self.body.clamp(pose.to(self.body.dtype).expand(n, -1).clone())
        return q, torch.zeros(n, dtype=self.body.dtype, device=self.body.device)

    def predicted(self, q: torch.Tensor) -> torch.Tensor:
        """The particles ``q`` moved on before the diffusion (``settings.predict``): by the estimate's last
        change times ``predict_gain``, capped at one frame's step, in every degree of freedom
        (``"velocity"``) or in the root's horizontal position alone (``"translation"``); ``q`` itself for
        ``"none"`` or fewer than two estimates."""
        cfg = self.settings
        if cfg.predict == "none" or len(self.history) < 2:
            return q
        v = (self.history[-1] - self.history[-2]) * cfg.predict_gain
        v = torch.maximum(torch.minimum(v, self.step_size), -self.step_size)
        if cfg.predict == "translation":
            keep = torch.zeros_like(v)
            keep[list(self.body.position_dofs[:2])] = 1.0
            v = v * keep
        return self.body.clamp(q + v)

    def displacement(self) -> torch.Tensor | None:
        """``P_{t-1} - P_{t-1-m}`` of the torso position from the filter's own outputs, or None
        (in time's order: also while ``backward``)."""
        lag = self.settings.orientation_lag
        if len(self.history) <= lag:
            return None
        tx, ty, tz = self.body.position_dofs
        a, b = self.history[-1], self.history[-1 - lag]
        if self.backward:  # the later frame came first: the displacement is the other way round
            a, b = b, a
        return torch.stack([a[tx] - b[tx], a[ty] - b[ty]])

    def _limb_candidates(self, q: torch.Tensor, dofs: tuple[int, ...], n: int, generator: torch.Generator) -> torch.Tensor:
        """``n`` particles drawn from ``q`` with the limb's ``dofs`` spread anew over their joint limits.

        A regular lattice over the limits (every degree of freedom takes ``n``
        evenly spaced values), shifted at random each time, so that successive
        frames fill the gaps.
        """
        d = torch.as_tensor(dofs, dtype=torch.long, device=q.device)
        base = q[torch.randint(q.shape[0], (n,), generator=generator, device=q.device)].clone()
        u = lattice(n, d.numel(), q.dtype, q.device)  # (n, d) in (-1, 1)
        shift = torch.rand(d.numel(), generator=generator, dtype=q.dtype, device=q.device) * 2.0
        u = torch.remainder(u + 1.0 + shift, 2.0) * 0.5  # (0, 1)
        lo, hi = self.body.lower[d], self.body.upper[d]
        base[:, d] = lo + u * (hi - lo)
        return base

    # the grid of the hull's points near the floor that leg candidates aim at (m): half-side, step, levels
    HULL_BOX = dict(radius=0.75, step=0.05, z0=0.04, z1=0.58, dz=0.06)

    def _feet(self, maps: FrameMaps, q: torch.Tensor) -> torch.Tensor:
        """The hull's grid points near the floor around the particles ``q``' mean place; kept for the
        frame's other walks (hypotheses, passes) while that place stays within 0.2 m. With them, the
        ankles' heights in the body's standing zero pose (:attr:`_ankle_z`; the body's shape may change
        between frames)."""
        tx, ty, tz = self.body.position_dofs
        xy = (float(q[:, tx].mean()), float(q[:, ty].mean()))
        kept = self._feet_kept
        if kept is None or kept[0] is not maps or math.dist(kept[1], xy) > 0.2:
            kept = self._feet_kept = (maps, xy, hull_points(maps, xy, **self.HULL_BOX))
            stand = self.body.zero_pose(1)
            stand[0, tz] = self.body.standing_height
            z = self.body.joints(stand)[0, :, 2]
            self._ankle_z = {j: float(z[j]) for j, _ in self._legs.values()}
        return kept[2]

    def _hull_candidates(self, q: torch.Tensor, leg: tuple[int, tuple[int, ...]], feet: torch.Tensor, n: int, generator: torch.Generator) -> torch.Tensor:
        """``n`` particles drawn from ``q`` with the leg's ankle put at targets drawn from the grid cells
        of ``feet (M, 3)`` (anywhere in the cell, at the ankle's standing height at least)."""
        joint, dofs = leg
        base = q[torch.randint(q.shape[0], (n,), generator=generator, device=q.device)]
        box = self.HULL_BOX
        cell = torch.tensor([box["step"], box["step"], box["dz"]], dtype=q.dtype, device=q.device)
        target = feet[torch.randint(feet.shape[0], (n,), generator=generator, device=q.device)].to(q.dtype)
        target = target + (torch.rand(n, 3, generator=generator, dtype=q.dtype, device=q.device) - 0.5) * cell
        target[:, 2] = target[:, 2].clamp(min=self._ankle_z[joint])
        if getattr(self.likelihood, "native", False):  # the same steps in C (3.6 ms -> 0.1 for 32 poses)
            return native.reach_native(self.body, base, joint, dofs, target)
        return self.body.reach(base, joint, dofs, target)

    def forget(self, start_pose: torch.Tensor | None = None) -> None:
        """Forget the state: the next frame is searched for anew, or, given ``start_pose (D,)``,
        filtered from it as from the search's pose (``init_passes`` wide walks), with no search."""
        self.particles = self.log_w = None
        self.start_pose = start_pose
        self.history.clear()
        self._low_fit = self._since_turn = self._since_search = 0
        self._away_for = self._along_for = 0
        self.backward = False

    # ------------------------------------------------------------ one frame
    def _walk(self, q: torch.Tensor, lw: torch.Tensor, maps: FrameMaps, disp, reinit: bool, generator: torch.Generator | None = None):
        """One frame's walk of the factor tree from particles ``q`` (weights ``lw``): ``(q, lw, stages, t_diffusion, t_likelihood)``.
        Its random draws come from ``generator`` (the filter's own when None)."""
        generator = self.generator if generator is None else generator
        cfg = self.settings
        t_diff = t_lik = 0.0
        stages: list = []
        # after a (re)initialisation the first frame is walked several times: the
        # search found the torso and a stance, these passes fit the limbs,
        # with wide steps first, narrowing to the usual one-frame step
        passes = cfg.init_passes if reinit else 1
        for k in range(passes):
            step = self.step_size * float(passes - k)
            stages = []
            for i, factor in enumerate(self.body.factors):
                for j, dofs in enumerate(self.diffusion.stages(factor.dofs)):
                    t0 = time.perf_counter()
                    q = self.body.clamp(self.diffusion(q, lw, dofs, step, generator))
                    t1 = time.perf_counter()
                    whole = cfg.root_parts == "whole" or (reinit and k < passes - 1)
                    parts = None if (i == 0 and whole) else factor.cumulative_parts
                    leg = self._legs.get(i)
                    if i > 0 and factor.parent == 0 and (cfg.limb_search or cfg.limb_parts == "whole" or leg is not None):
                        limb_dofs, limb_parts = self.body.subtree(i)
                        parts = tuple(sorted(set(factor.cumulative_parts) | set(limb_parts)))
                        if j == 0:
                            extra = [self._limb_candidates(q, limb_dofs, cfg.limb_search, generator)] if cfg.limb_search else []
                            if leg is not None:
                                feet = self._feet(maps, q)
                                if feet.shape[0]:
                                    extra.append(self._hull_candidates(q, leg, feet, cfg.hull_search, generator))
                            q = torch.cat([q, *extra])
                    lw = self.likelihood(q, maps, parts=parts, displacement=disp, use_orientation=(i == 0))
                    lw = torch.nan_to_num(lw, nan=-1e30, neginf=-1e30)
                    stages.append((i, q, lw))
                    t_diff += t1 - t0
                    t_lik += time.perf_counter() - t1
        return q, lw, stages, t_diff, t_lik

    def _estimate(self, q: torch.Tensor, lw: torch.Tensor) -> torch.Tensor:
        """The frame's estimate from the final particles: their weighted mean (circular heading) or the best."""
        if self.settings.estimate == "best":
            return self.body.clamp(q[int(lw.argmax())].clone())
        wn = Weights(lw).normalised
        pose = (wn[:, None] * q).sum(0)
        h = self.body.heading_dof
        pose[h] = _circular_mean(q[:, h], wn)
        # keep the heading continuous with the particles (no wrap jump)
        pose[h] = pose[h] + 2 * math.pi * torch.round((q[int(lw.argmax()), h] - pose[h]) / (2 * math.pi))
        return self.body.clamp(pose)

    def _refine(self, pose: torch.Tensor, q: torch.Tensor, lw: torch.Tensor, maps: FrameMaps, disp, judge: bool):
        """The estimate refined (``filter.refine``), the particles moved with it, and (when refined or
        ``judge``) its objective: ``(pose, q, objective or None)``."""
        r = self.settings.refinement
        if r.mode == "none":
            if not judge:
                return pose, q, None
            with torch.no_grad():
                return pose, q, float(self.likelihood.objective(pose[None], maps, displacement=disp)[0])
        cands = pose[None] if r.mode == "estimate" else torch.cat([pose[None], q[torch.topk(lw, min(r.k, lw.numel())).indices]])
        prev = self.history[-1] if self.history else None
        refined, obj = refine_poses(self.likelihood, cands, maps, self.step_size, r, previous=prev, displacement=disp)
        i = int(obj.argmin())
        best = refined[i]
        return best, self.body.clamp(q + (best - pose)), float(obj[i])  # the particles follow the estimate

    @torch.no_grad()
    def step(self, maps: FrameMaps) -> FrameResult:
        """Track one frame; returns its estimate."""
        cfg = self.settings
        timings: dict[str, float] = {}
        seen = int(maps.seen(cfg.min_silhouette).sum())
        reinit = False
        starts = None  # the hypotheses this frame is filtered from: (particles, log weights, turned)
        if self.particles is None or (self._low_fit >= cfg.lost_frames and seen >= 2):
            t0 = time.perf_counter()
            if self.start_pose is not None:  # a pose given for this frame: walked as the search's would be, instead of them
                poses, self.start_pose = self.start_pose.to(self.body.dtype)[None], None
            else:
                poses = initial_poses(self.body, self.likelihood, maps, floor_bounds(maps.cameras), cfg.init_grid, turns=cfg.init_turns)
            starts = []
            for p in poses:
                self.reset(p)
                starts.append((self.particles, self.log_w, False, "init"))
            self.history.clear()
            self._low_fit = 0
            self._since_turn = self._since_search = 0
            self._away_for = self._along_for = 0
            reinit = True
            timings["init"] = time.perf_counter() - t0

        flipped = False
        disp = self.displacement()
        if starts is None:
            q, lw = self.predicted(self.particles), self.log_w
            away = moving = False
            if disp is not None and "O" in self.likelihood.selected and self.history:
                # the pseudo-observation's premise: people walk forwards. Facing away
                # from a clear displacement means a front/back confusion: turn around
                # (with turn_every, the turned particles are a hypothesis tested now).
                if float(disp.norm()) * self.fps / cfg.orientation_lag > cfg.turn_speed:
                    h = self.history[-1][self.body.heading_dof]
                    travel = torch.atan2(disp[1], disp[0])
                    off = torch.remainder(h - travel + math.pi, 2 * math.pi) - math.pi
                    away = abs(float(off)) > math.radians(120)
                    # moving along the body's front-back axis: then O tells the front from the back
                    moving = abs(math.cos(float(off))) > math.cos(math.pi / 4)
            self._away_for = self._away_for + 1 if away else 0
            self._along_for = self._along_for + 1 if moving else 0
            away, moving = self._away_for >= cfg.turn_persist, self._along_for >= cfg.turn_persist
            self._since_turn += 1
            # the periodic test only while the subject moves forwards or backwards (with O): standing
            # or stepping sideways, O scores both headings alike and the silhouettes decide alone
            periodic = self._since_turn >= cfg.turn_every and (moving or "O" not in self.likelihood.selected)
            if cfg.turn_every and (away or periodic):
                starts = [(q, lw, False, None), (self.body.turned_around(q), lw, True, None)]
                self._since_turn = 0
            elif away:
                q, flipped = self.body.turned_around(q), True
            if starts is None:
                starts = [(q, lw, False, None)]
            self._since_search += 1
            if cfg.search_every and self._since_search >= cfg.search_every and seen >= 2:
                t0 = time.perf_counter()
                found = initial_poses(self.body, self.likelihood, maps, floor_bounds(maps.cameras), cfg.init_grid)[0]
                starts.append((*self._set_at(found), False, "periodic"))
                self._since_search = 0
                timings["init"] = time.perf_counter() - t0
        t_diff = t_lik = t_ref = 0.0
        best = None
        for k, (q0, lw0, turned, searched) in enumerate(starts):
            gen = self._search_generator if searched == "periodic" else None
            q, lw, stages, td, tl = self._walk(q0, lw0, maps, disp, searched is not None, gen)
            t0 = time.perf_counter()
            pose, q, obj = self._refine(self._estimate(q, lw), q, lw, maps, disp, judge=len(starts) > 1)
            t_ref += time.perf_counter() - t0
            t_diff, t_lik = t_diff + td, t_lik + tl
            img = None
            if len(starts) > 1 and cfg.turn_judge == "both":  # the images' own say, without O
                img = float(self.likelihood.objective(pose[None], maps, displacement=disp, use_orientation=False)[0])
            # a later hypothesis must explain the frame better by the margin (the search's best pose by any)
            margin = 0.0 if (k == 0 or reinit) else cfg.turn_margin
            if best is None or (obj < best[0] - margin and (img is None or best[7] is None or img < best[7] + margin)):
                best = (obj if obj is not None else 0.0, pose, q, lw, stages, turned, searched, img)
        _, pose, q, lw, self.stages, turned, searched, _ = best
        flipped = flipped or turned
        if flipped:  # the travel is judged against the new heading from here
            self._away_for = self._along_for = 0
        if searched == "periodic":  # the search's set won: the frame is a re-initialisation
            reinit = True
            self.history.clear()
            self._since_turn = 0
        self.particles, self.log_w = q, lw
        if cfg.refinement.mode != "none":
            timings["refine"] = t_ref
        fit = _fit(self.likelihood, pose, maps)
        self._low_fit = self._low_fit + 1 if (fit < cfg.lost_fit and seen >= 2) else 0
        self.history.append(pose)
        if len(self.history) > cfg.orientation_lag + 2:
            self.history.pop(0)
        timings.update(diffusion=t_diff, likelihood=t_lik)
        return FrameResult(
            pose=pose, fit=fit, ess=Weights(lw).ess, reinitialised=reinit, turned=flipped, seen=seen, timings=timings
        )
