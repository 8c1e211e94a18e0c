"""Structured configs of ``mocap-track`` (dataclasses in Hydra's ConfigStore) and their validation.

The YAML files in ``conf/`` choose among options; these dataclasses fix the
keys and types, and :func:`validate` checks every value before any work is
done, with a message that lists the allowed choices.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

from hydra.core.config_store import ConfigStore

__all__ = ["TrackConfig", "register", "validate", "ConfigError"]

PRESETS = ("home", "occlusion", "open")


class ConfigError(ValueError):
    """A configuration value that cannot be used."""


@dataclass
class CaptureConfig:
    path: Optional[str] = None  # a capture folder; None: a synthetic scene (preset) or the default scene
    preset: Optional[str] = None  # home | occlusion | open (a generated, cached scene)
    scene_frames: Optional[int] = None  # length of a generated scene (its preset's default if None)
    scene_seed: int = 0
    frames: Optional[int] = None  # track only the first N frames
    start: int = 0
    decode: str = "process"  # process: frames decoded in a child process (no GIL shared with the tracker); thread: in threads of this one


@dataclass
class BodyConfig:
    name: str = "paper8"
    height: Optional[float] = None  # None: scene.toml's subject height, else the reference 1.75 m


@dataclass
class ScoresConfig:
    name: str = "PCO"


@dataclass
class DiffusionConfig:
    name: str = "adaptive"
    particles: int = 50  # adaptive: the particle count; static: N x K
    noise: float = 0.5  # adaptive: noise sd as a fraction of the per-frame max step
    scheme: str = "systematic"  # adaptive: resampling scheme
    points: int = 10  # static: K points per surviving particle
    span: float = 1.0  # static: half-width of the explored interval / max step


@dataclass
class DeviceConfig:
    name: str = "cpu"  # cpu | cuda | auto
    threads: Optional[int] = None  # torch CPU threads (None: one per core but the one the decoding process takes)


@dataclass
class Temperatures:
    P: float = 0.3
    C: float = 1.0
    O: float = 0.05


@dataclass
class ObserveConfig:
    scale: float = 0.5
    threshold: float = 0.1
    background_method: str = "difference"
    morph_kernel: int = 3
    edge_method: str = "sobel"
    edges: str = "near_silhouette"
    distance_method: str = "fast"
    max_distance: float = 30.0
    background_samples: int = 25  # frames sampled when the background is estimated


@dataclass
class LikelihoodConfig:
    path: str = "samples"  # samples | dense
    lookup: str = "nearest"  # nearest | bilinear
    n_along: int = 6
    n_across: int = 3
    n_outline: int = 6
    sigma: float = 0.5
    union: bool = True  # overlapping parts counted once, as a renderer draws them (sample path)
    occluders: bool = True  # leave out model points behind the obstacles scene.toml describes
    compile: bool = True  # torch.compile the sample path (first run compiles ~30 s, then inductor's disk cache: seconds); falls back to eager
    profile: bool = False  # split the likelihood's time into kinematics, projection, scores (run.json)


@dataclass
class FilterConfig:
    estimate: str = "mean"  # mean | best
    orientation_lag: int = 5  # m
    predict: str = "none"  # none (random walk, the paper) | velocity (constant velocity, damped)
    predict_gain: float = 0.8
    turn_speed: float = 0.3
    lost_fit: float = 0.2
    lost_frames: int = 10
    init_grid: float = 0.1
    init_passes: int = 5  # factor-tree passes on the frame of a (re)initialisation
    root_parts: str = "whole"  # whole: the torso factor is weighted with the whole body, limbs as they were; own: its own parts only (strictly factored)


@dataclass
class OutputConfig:
    overlay_every: int = 50  # draw the model over the cameras every k-th frame (0: never)
    video: bool = False  # overlay.mp4: the model over the four views, every frame (costs ~40 ms a frame)
    plots: bool = True
    progress: bool = True
    save_particles: bool = False


@dataclass
class CheckConfig:
    calibration: bool = True  # before tracking: carve the first second's silhouettes, warn about a camera that disagrees (run.json)
    calibration_frames: int = 4  # frames spread over the first second
    calibration_threshold: float = 0.7  # a camera whose agreement with the others' hull is below this is named


@dataclass
class TrackConfig:
    capture: CaptureConfig = field(default_factory=CaptureConfig)
    body: BodyConfig = field(default_factory=BodyConfig)
    scores: ScoresConfig = field(default_factory=ScoresConfig)
    diffusion: DiffusionConfig = field(default_factory=DiffusionConfig)
    device: DeviceConfig = field(default_factory=DeviceConfig)
    temperatures: Temperatures = field(default_factory=Temperatures)
    observe: ObserveConfig = field(default_factory=ObserveConfig)
    likelihood: LikelihoodConfig = field(default_factory=LikelihoodConfig)
    filter: FilterConfig = field(default_factory=FilterConfig)
    output: OutputConfig = field(default_factory=OutputConfig)
    check: CheckConfig = field(default_factory=CheckConfig)
    seed: int = 0
    resume: bool = True  # skip a run whose folder already holds complete results of the same config


def register() -> None:
    """Put the schema into Hydra's ConfigStore as ``track_schema``."""
    ConfigStore.instance().store(name="track_schema", node=TrackConfig)


def _choice(value, allowed, what):
    if value not in allowed:
        raise ConfigError(f"{what}={value!r} is not allowed; choose one of {list(allowed)}")


def _positive(value, what, integer=False):
    ok = value is not None and (value > 0) and math.isfinite(value)
    if not ok or (integer and int(value) != value):
        raise ConfigError(f"{what} must be a positive {'integer' if integer else 'number'}, got {value!r}")


def validate(cfg) -> None:
    """Check every value of a composed track config; raises :class:`ConfigError` naming the key."""
    from .body import BODY_MODELS
    from .filter import DIFFUSIONS, RESAMPLERS
    from .observe import BACKGROUND_METHODS, DISTANCE_METHODS, EDGE_METHODS, EDGE_MODES
    from .scores import parse_scores

    c = cfg.capture
    if c.preset is not None:
        _choice(c.preset, PRESETS, "capture.preset")
    if c.frames is not None:
        _positive(c.frames, "capture.frames", integer=True)
    if c.scene_frames is not None:
        _positive(c.scene_frames, "capture.scene_frames", integer=True)
    if c.start < 0:
        raise ConfigError(f"capture.start must be >= 0, got {c.start}")
    _choice(c.decode, ("process", "thread"), "capture.decode")
    if not (str(cfg.body.name).endswith(".urdf")):
        _choice(cfg.body.name, BODY_MODELS, "body")
    if cfg.body.height is not None:
        _positive(cfg.body.height, "body.height")
    try:
        parse_scores(cfg.scores.name)
    except ValueError as e:
        raise ConfigError(f"scores: {e}") from None
    d = cfg.diffusion
    _choice(d.name, tuple(DIFFUSIONS), "diffusion")
    _positive(d.particles, "diffusion.particles", integer=True)
    _choice(d.scheme, tuple(RESAMPLERS), "diffusion.scheme")
    _positive(d.points, "diffusion.points", integer=True)
    if d.name == "static" and d.particles % d.points:
        raise ConfigError(f"static diffusion needs diffusion.particles to be a multiple of diffusion.points ({d.points}), got {d.particles}")
    if not d.noise >= 0:
        raise ConfigError(f"diffusion.noise must be >= 0, got {d.noise}")
    _positive(d.span, "diffusion.span")
    _choice(cfg.device.name, ("cpu", "cuda", "auto"), "device")
    for k in ("P", "C", "O"):
        _positive(getattr(cfg.temperatures, k), f"temperatures.{k}")
    o = cfg.observe
    _positive(o.scale, "observe.scale")
    if o.scale > 1:
        raise ConfigError(f"observe.scale must be at most 1, got {o.scale}")
    _choice(o.background_method, tuple(BACKGROUND_METHODS), "observe.background_method")
    _choice(o.edge_method, tuple(EDGE_METHODS), "observe.edge_method")
    _choice(o.edges, tuple(EDGE_MODES), "observe.edges")
    _choice(o.distance_method, tuple(DISTANCE_METHODS), "observe.distance_method")
    _positive(o.max_distance, "observe.max_distance")
    lk = cfg.likelihood
    _choice(lk.path, ("samples", "dense"), "likelihood.path")
    _choice(lk.lookup, ("nearest", "bilinear"), "likelihood.lookup")
    for k in ("n_along", "n_across", "n_outline"):
        _positive(getattr(lk, k), f"likelihood.{k}", integer=True)
    f = cfg.filter
    _choice(f.estimate, ("mean", "best"), "filter.estimate")
    _choice(f.predict, ("none", "velocity"), "filter.predict")
    _choice(f.root_parts, ("whole", "own"), "filter.root_parts")
    _positive(f.orientation_lag, "filter.orientation_lag", integer=True)
    _positive(f.init_passes, "filter.init_passes", integer=True)
    if cfg.output.overlay_every < 0:
        raise ConfigError(f"output.overlay_every must be >= 0, got {cfg.output.overlay_every}")
    ck = getattr(cfg, "check", None)  # None: a config saved before the check existed
    if ck is not None:
        _positive(ck.calibration_frames, "check.calibration_frames", integer=True)
        if not 0 < ck.calibration_threshold < 1:
            raise ConfigError(f"check.calibration_threshold must be between 0 and 1, got {ck.calibration_threshold!r}")
