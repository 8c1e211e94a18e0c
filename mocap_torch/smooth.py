"""Offline smoothing of the tracked joint trajectories (``output.smooth``).

``output.smooth=butterworth`` low-passes every joint coordinate with a
zero-lag Butterworth filter, as biomechanics tools do (Winter; Pose2Sim's
``butterworth``): a Butterworth low-pass of order ``smooth_order / 2`` with
cut-off ``smooth_cutoff`` Hz run forwards and then backwards over the frames
(``scipy.signal.sosfiltfilt``), so the phase lags cancel and the combined
filter has order ``smooth_order``. **Convention**: ``smooth_order`` is the
order of the whole zero-lag filter, the way biomechanics papers state a
"4th-order zero-lag Butterworth" (2nd order each way); it must be even. The
cut-off is the single pass's -3 dB frequency, not corrected for the double
pass (the combined filter is -6 dB there), as in Pose2Sim and scipy's
``filtfilt``. Each end is padded by an odd reflection of ``3 (order / 2 + 1)``
frames (9 at order 4), ``filtfilt``'s own default, and a run must be longer
than that padding to be filtered.

The default cut-off, 6 Hz, is the usual one for walking (Winter's residual
analysis puts most gait markers at 4-7 Hz, and Pose2Sim ships 6 Hz, order 4):
at 30 frames/s it keeps 0.4 of the Nyquist band; the suite's measurement is
in the README.

Frames are smoothed per **contiguous run** of frames that the filter tracked
with its state carried over. A run ends:

- at a frame flagged ``unseen`` (fewer than two cameras saw the subject): it
  belongs to no run, and ``trajectory.trc`` leaves its fields **empty** (NaN
  here, empty TRC fields, invalid C3D points): nothing is filled in where the
  cameras did not see; ``trajectory_raw.trc`` keeps the filter's estimate;
- at a gap (frame indices that jump, or joints that are not finite), which
  stays empty too;
- before a ``reinit`` frame (the subject searched for anew: the track after it
  is another one, so the two are not blended).

A run of no more than the padding's length is left raw. Each frame's fate is
in ``states.csv``'s ``trajectory`` column (``smoothed``, ``raw``, ``empty``)
and the runs in ``run.json``'s ``smoothing``. With ``output.smooth=none``
(the default) the trajectory is written as tracked, every frame ``raw``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._checks import check_choice, check_positive

__all__ = ["SMOOTHERS", "SmoothSettings", "Smoothed", "butterworth", "padding", "contiguous_runs", "smooth_trajectory"]

SMOOTHERS = ("none", "butterworth")


@dataclass(frozen=True)
class SmoothSettings:
    """The ``output.smooth*`` keys: ``smooth`` (one of :data:`SMOOTHERS`), ``smooth_cutoff`` (Hz), ``smooth_order`` (even)."""

    smooth: str = "none"
    smooth_cutoff: float = 6.0
    smooth_order: int = 4

    def __post_init__(self) -> None:
        check_choice(self.smooth, SMOOTHERS, "smooth")
        check_positive(self.smooth_cutoff, "smooth_cutoff")
        check_positive(self.smooth_order, "smooth_order", integer=True)
        if int(self.smooth_order) % 2:
            raise ValueError(f"smooth_order is the zero-lag filter's order (half of it each way) and must be even, got {self.smooth_order!r}")

    def check_rate(self, fps: float) -> None:
        """The cut-off must lie below the Nyquist frequency of the capture's frame rate."""
        if self.smooth != "none" and not self.smooth_cutoff < fps / 2:
            raise ValueError(f"smooth_cutoff must be below half the frame rate ({fps:g} frames/s: {fps / 2:g} Hz), got {self.smooth_cutoff!r}")


def padding(order: int = 4) -> int:
    """Frames of odd reflection at each end of a run: ``3 (order / 2 + 1)``, ``scipy.signal.filtfilt``'s default."""
    return 3 * (int(order) // 2 + 1)


def butterworth(x: np.ndarray, fps: float, cutoff: float = 6.0, order: int = 4, axis: int = 0) -> np.ndarray:
    """Zero-lag Butterworth low-pass of one contiguous run ``x`` along ``axis`` (frames at ``fps``).

    A Butterworth of order ``order / 2`` and cut-off ``cutoff`` Hz, forwards
    then backwards (:func:`scipy.signal.sosfiltfilt`, padding :func:`padding`
    by odd reflection): the same as ``filtfilt(*butter(order // 2, cutoff,
    fs=fps), x)``. Raises ValueError when ``x`` has no more frames than the padding.
    """
    x = np.asarray(x, dtype=np.float64)
    n = padding(order)
    if x.shape[axis] <= n:
        raise ValueError(f"a run of {x.shape[axis]} frames is too short for the zero-lag filter of order {order} (it needs more than {n})")
    from scipy import signal  # here: about 0.5 s of imports, which a run with no smoothing (the default) does not need

    sos = signal.butter(int(order) // 2, float(cutoff), btype="low", fs=float(fps), output="sos")
    return signal.sosfiltfilt(sos, x, axis=axis, padtype="odd", padlen=n)


def contiguous_runs(keep: np.ndarray, breaks: np.ndarray | None = None) -> list[tuple[int, int]]:
    """``[start, end)`` of the runs of consecutive True in ``keep (F,)``; a True in ``breaks (F,)`` starts a new run there."""
    keep = np.asarray(keep, dtype=bool)
    brk = np.zeros_like(keep) if breaks is None else np.asarray(breaks, dtype=bool)
    out, start = [], None
    for i, k in enumerate(keep):
        if start is not None and (not k or brk[i]):
            out.append((start, i))
            start = None
        if k and start is None:
            start = i
    if start is not None:
        out.append((start, len(keep)))
    return out


@dataclass
class Smoothed:
    """A trajectory to write and what was done to each frame.

    Attributes:
        joints: ``(F, J, 3)`` smoothed in the long runs, raw in the short ones, NaN at the frames left out.
        status: ``(F,)`` per frame ``smoothed``, ``raw`` (as tracked) or ``empty`` (left out: unseen, a gap).
        runs: the smoothed runs ``[start, end)`` (positions in the trajectory, not frame indices).
        short: the runs left raw because too short for the filter.
        settings: the settings used.
    """

    joints: np.ndarray
    status: np.ndarray
    runs: list = field(default_factory=list)
    short: list = field(default_factory=list)
    settings: SmoothSettings = field(default_factory=SmoothSettings)

    def summary(self, first: int = 0) -> dict:
        """For ``run.json`` / ``metrics.json``: the method, and the runs as capture frame indices ``[start, end)`` from ``first``."""
        s = self.settings
        d = {"method": s.smooth}
        if s.smooth == "none":
            return d
        d.update(
            cutoff_hz=float(s.smooth_cutoff), order=int(s.smooth_order), padding_frames=padding(s.smooth_order),
            frames_smoothed=int((self.status == "smoothed").sum()), frames_raw=int((self.status == "raw").sum()),
            frames_empty=int((self.status == "empty").sum()),
            runs=[[first + a, first + b] for a, b in self.runs], short_runs_left_raw=[[first + a, first + b] for a, b in self.short],
        )  # fmt: skip
        return d


def smooth_trajectory(
    joints: np.ndarray,
    fps: float,
    settings: SmoothSettings | None = None,
    unseen: np.ndarray | None = None,
    restart: np.ndarray | None = None,
    index: np.ndarray | None = None,
) -> Smoothed:
    """Smooth ``joints (F, J, 3)`` (metres, frames at ``fps``) per contiguous run, as the module docstring says.

    Args:
        unseen: ``(F,)`` True at frames flagged ``unseen``: left out (NaN), and they end a run.
        restart: ``(F,)`` True at frames where the filter started anew (``reinit``): a run starts there.
        index: ``(F,)`` the capture's frame indices; where they jump, a run ends (the gap stays empty).
    """
    s = settings or SmoothSettings()
    x = np.array(joints, dtype=np.float64)
    F = x.shape[0]
    if s.smooth == "none":
        return Smoothed(x, np.full(F, "raw", dtype=object), settings=s)
    s.check_rate(fps)
    finite = np.isfinite(x.reshape(F, -1)).all(1)
    keep = finite & ~(np.zeros(F, bool) if unseen is None else np.asarray(unseen, bool))
    breaks = np.zeros(F, bool) if restart is None else np.asarray(restart, bool).copy()
    if index is not None and F > 1:
        breaks[1:] |= np.diff(np.asarray(index)) != 1
    out = np.full_like(x, np.nan)
    status = np.full(F, "empty", dtype=object)
    runs, short = [], []
    for a, b in contiguous_runs(keep, breaks):
        if b - a > padding(s.smooth_order):
            out[a:b] = butterworth(x[a:b], fps, s.smooth_cutoff, s.smooth_order, axis=0)
            status[a:b] = "smoothed"
            runs.append((a, b))
        else:
            out[a:b] = x[a:b]
            status[a:b] = "raw"
            short.append((a, b))
    return Smoothed(out, status, runs, short, s)
