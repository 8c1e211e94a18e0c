"""The structured configs of ``mocap-track``, mirrored from the settings of the objects they build.

Each config node that builds an object has exactly the fields of that
object's settings dataclass, with its defaults (stated once, in the class):

| node | builds |
| --- | --- |
| ``diffusion`` (``adaptive`` or ``static``) | :class:`~mocap_torch.filter.AdaptiveDiffusion`, :class:`~mocap_torch.filter.StaticDiffusion` |
| ``filter`` | :class:`~mocap_torch.filter.FilterSettings` |
| ``scores.name``, ``temperatures``, ``likelihood`` | :class:`~mocap_torch.scores.LikelihoodSettings` (``likelihood`` adds ``compile``, ``native`` and ``profile``: how it runs, not what it computes) |
| ``observe`` | :class:`~mocap_torch.observe.ObserveSettings` |
| ``body`` | :func:`~mocap_torch.body.load_body` (``name``, ``height``) |

:func:`settings` builds them from a composed config, which checks every
value in one place (each class's ``__post_init__``); :func:`validate` adds the
checks of the run's own nodes (``capture``, ``device``, ``output``,
``check``). A bad value fails before any work with a :class:`ConfigError`
naming the key and, for a choice, the allowed values.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass, field
from typing import Any, Optional

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, OmegaConf

from ._checks import check_choice, check_positive, check_range
from .body import BODY_MODELS
from .filter import AdaptiveDiffusion, FilterSettings, StaticDiffusion
from .observe import ObserveSettings
from .scores import LikelihoodSettings, Temperatures, parse_scores
from .smooth import SmoothSettings

__all__ = ["TrackConfig", "TrackSettings", "register", "settings", "validate", "ConfigError", "mirror", "DIFFUSION_NODES", "smoothing", "shape_groups"]

PRESETS = ("home", "occlusion", "open")
DIFFUSION_NODES = {"adaptive": AdaptiveDiffusion, "static": StaticDiffusion}


class ConfigError(ValueError):
    """A configuration value that cannot be used."""


def _plain(tp):
    """A type OmegaConf takes: ``X | None`` -> ``Optional[X]`` (recursively in tuples)."""
    if isinstance(tp, types.UnionType) or typing.get_origin(tp) is typing.Union:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return Optional[_plain(args[0])] if len(args) == 1 else Any
    if typing.get_origin(tp) is tuple:
        return typing.Tuple[tuple(_plain(a) for a in typing.get_args(tp))]
    return tp


def mirror(cls, name: str, exclude=(), extra: dict | None = None) -> type:
    """A mutable dataclass with the init fields of the (frozen) settings class ``cls``, their types and defaults.

    Hydra needs mutable nodes; mirroring keeps the keys one to one with the
    class and its defaults stated once. ``extra`` adds ``{name: (type, default)}``.
    """
    hints = typing.get_type_hints(cls)
    spec = []
    for f in dataclasses.fields(cls):
        if not f.init or f.name in exclude:
            continue
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        spec.append((f.name, _plain(hints[f.name]), field(default=default)))
    for k, (tp, default) in (extra or {}).items():
        spec.append((k, tp, field(default=default)))
    return dataclasses.make_dataclass(name, spec)


# ---------------------------------------------------------------- the nodes
@dataclass
class CaptureConfig:
    path: Optional[str] = None  # a capture folder; None: a synthetic scene (preset) or the default scene
    preset: Optional[str] = None  # home | occlusion | open (a generated, cached scene)
    scene_frames: Optional[int] = None  # length of a generated scene (its preset's default if None)
    scene_seed: int = 0
    frames: Optional[int] = None  # track only the first N frames
    start: int = 0
    decode: str = "process"  # process: frames decoded in a child process (no GIL shared with the tracker); thread: in threads of this one
    reduce: bool = True  # frames decoded straight to the processing size when it is 1/2, 1/4 ... of theirs (videos: the decoder's area filter; images: float32 block means, the tracker's own resize to the bit); false: full size, resized after


@dataclass
class BodyConfig:
    name: str = "paper8"  # paper8 | full | a .urdf path
    height: Optional[float] = None  # None: scene.toml's subject height, else the reference 1.75 m
    shape: str = "auto"  # auto: fitted to the first seconds (>= 2 cameras seeing the subject) | none: the table scaled by height | a body_shape.json
    shape_seconds: float = 2.0  # auto: the first seconds tracked to fit it
    shape_rate: float = 30.0  # the start pass (auto, or a file with filter.start=backward) tracks at most this many frames a second: every k-th frame of a faster capture; 0: every frame
    shape_frames: int = 8  # auto: frames spread over them that the fit uses
    shape_spread: float = 0.2  # auto: each fitted factor within 1 +- this of the table's
    shape_groups: list = field(default_factory=lambda: ["thigh+shin"])  # auto: the segments fitted, e.g. [thigh+shin,trunk]: one factor per group, shared by its "+"-joined segments
    shape_girth: str = "keep"  # auto: keep (the table's, or the fit's where girth is in shape_groups) | area: set first so that the model covers as many pixels as the silhouettes (measured well, tracked no better: README)
    shape_trade: Optional[str] = None  # auto: a segment (trunk) whose factor moves against the groups' so that the stature stays; None: the groups alone


@dataclass
class ScoresConfig:
    name: str = "PCO"


@dataclass
class DeviceConfig:
    name: str = "cpu"  # cpu | cuda | auto
    threads: Optional[int] = None  # torch CPU threads (None: one per core but the one the decoding process takes)


@dataclass
class OutputConfig:
    overlay_every: int = 50  # draw the model over the cameras every k-th frame (0: never)
    video: bool = False  # overlay.mp4: the model over the four views, every frame
    plots: bool = True
    progress: bool = True
    smooth: str = "none"  # none | butterworth: zero-lag low-pass of trajectory.trc (trajectory_raw.trc keeps the tracked one); mocap_torch.smooth
    smooth_cutoff: float = 6.0  # Hz, the Butterworth's cut-off (below half the frame rate)
    smooth_order: int = 4  # order of the whole zero-lag filter (even: half of it forwards, half backwards)
    checkpoint_s: float = 5.0  # trajectory.trc rewritten (atomically) this often while tracking, so a killed run keeps its frames (0: at the end only)


@dataclass
class CheckConfig:
    calibration: bool = True  # before tracking: carve the first second's silhouettes, warn about a camera that disagrees (run.json)
    calibration_frames: int = 4  # frames spread over the first second
    calibration_threshold: float = 0.7  # a camera whose agreement with the others' hull is below this is named


TemperaturesConfig = mirror(Temperatures, "TemperaturesConfig")
ObserveConfig = mirror(ObserveSettings, "ObserveConfig")
LikelihoodConfig = mirror(
    LikelihoodSettings, "LikelihoodConfig", exclude=("scores", "temperatures"),
    # compile: torch.compile the sample path; native: the C lattice kernel on CPU (mocap_torch.scores.native); profile: time its stages (run.json)
    extra={"compile": (bool, True), "native": (bool, True), "profile": (bool, False)},
)  # fmt: skip
FilterConfig = mirror(FilterSettings, "FilterConfig")
DIFFUSION_CONFIGS = {name: mirror(cls, f"{name.capitalize()}DiffusionConfig") for name, cls in DIFFUSION_NODES.items()}


@dataclass
class TrackConfig:
    capture: CaptureConfig = field(default_factory=CaptureConfig)
    body: BodyConfig = field(default_factory=BodyConfig)
    scores: ScoresConfig = field(default_factory=ScoresConfig)
    diffusion: Any = MISSING  # conf/diffusion/{adaptive,static}.yaml: the nodes of DIFFUSION_CONFIGS
    device: DeviceConfig = field(default_factory=DeviceConfig)
    temperatures: TemperaturesConfig = field(default_factory=TemperaturesConfig)
    observe: ObserveConfig = field(default_factory=ObserveConfig)
    likelihood: LikelihoodConfig = field(default_factory=LikelihoodConfig)
    filter: FilterConfig = field(default_factory=FilterConfig)
    output: OutputConfig = field(default_factory=OutputConfig)
    check: CheckConfig = field(default_factory=CheckConfig)
    seed: int = 0
    resume: bool = True  # skip a run whose folder already holds complete results of the same config


def register() -> None:
    """Put the schemas into Hydra's ConfigStore: ``track_schema`` and ``schema/diffusion/{adaptive,static}``."""
    cs = ConfigStore.instance()
    cs.store(name="track_schema", node=TrackConfig)
    for name, node in DIFFUSION_CONFIGS.items():
        cs.store(group="schema/diffusion", name=name, node=node)


# ---------------------------------------------------------------- building and checking
@dataclass(frozen=True)
class TrackSettings:
    """The settings objects a track config builds (see the module docstring)."""

    body: str
    height: float | None
    likelihood: LikelihoodSettings
    diffusion: AdaptiveDiffusion | StaticDiffusion
    filter: FilterSettings
    observe: ObserveSettings
    compile: bool = True
    profile: bool = False
    native: bool = True


def _node(cfg, key: str) -> dict:
    n = cfg[key] if isinstance(cfg, (dict, DictConfig)) else getattr(cfg, key)
    return OmegaConf.to_container(n, resolve=True) if isinstance(n, DictConfig) else dict(n)


def _build(prefix: str, fn, **kw):
    """``fn(**kw)``, its ValueError turned into a ConfigError naming the config key."""
    try:
        return fn(**kw)
    except (ValueError, TypeError) as e:
        raise ConfigError(f"{prefix}{e}") from None


def shape_groups(groups) -> tuple[tuple[str, ...], ...]:
    """``body.shape_groups`` -> the shape fit's groups: ``["thigh+shin", "trunk"]`` -> ``(("thigh", "shin"), ("trunk",))``."""
    items = [groups] if isinstance(groups, str) else list(groups)
    out = tuple(tuple(n.strip() for n in str(g).split("+")) for g in items)
    if not out or not all(n.isidentifier() for g in out for n in g):
        raise ValueError(f"body.shape_groups: a list of groups of segment names joined by '+' (e.g. [thigh+shin,trunk]), got {groups!r}")
    return out


def settings(cfg) -> TrackSettings:
    """The settings objects of a composed track config; raises :class:`ConfigError` naming the key of a bad value."""
    body = _node(cfg, "body")
    name = str(body["name"])
    if not name.endswith(".urdf"):
        _build("", check_choice, value=name, allowed=BODY_MODELS, what="body")
    if body.get("height") is not None:
        _build("", check_positive, value=body["height"], what="body.height")
    _build("body.", check_positive, value=body["shape_seconds"], what="shape_seconds")
    _build("body.", check_positive, value=body["shape_frames"], what="shape_frames", integer=True)
    if body.get("shape_girth", "keep") not in ("keep", "area"):
        raise ConfigError(f"body.shape_girth: choose keep or area, got {body.get('shape_girth')!r}")
    rate = body.get("shape_rate", 30.0)
    if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not (rate >= 0 and math.isfinite(rate)):
        raise ConfigError(f"body.shape_rate: must be 0 (every frame) or a rate in frames a second, got {rate!r}")
    _build("", shape_groups, groups=body.get("shape_groups", ["thigh+shin"]))
    trade = body.get("shape_trade", None)
    if trade is not None and not (isinstance(trade, str) and trade.isidentifier()):
        raise ConfigError(f"body.shape_trade: a segment name (e.g. trunk) or null, got {trade!r}")
    if not 0 < float(body.get("shape_spread", 0.2)) < 1:
        raise ConfigError(f"body.shape_spread: must be between 0 and 1 (each factor within 1 +- it), got {body.get('shape_spread')!r}")
    if body["shape"] not in ("auto", "none") and not str(body["shape"]).endswith(".json"):
        raise ConfigError(f"body.shape: choose auto, none or a body_shape.json file, got {body['shape']!r}")
    scores = _node(cfg, "scores")["name"]
    _build("scores: ", parse_scores, selection=scores)
    temperatures = _build("temperatures.", Temperatures, **_node(cfg, "temperatures"))
    lk = _node(cfg, "likelihood")
    compile_, profile, native = bool(lk.pop("compile")), bool(lk.pop("profile")), bool(lk.pop("native"))
    likelihood = _build("likelihood.", LikelihoodSettings, scores=scores, temperatures=temperatures, **lk)
    d = _node(cfg, "diffusion")
    _build("", check_choice, value=d.get("name"), allowed=tuple(DIFFUSION_NODES), what="diffusion")
    diffusion = _build("diffusion.", DIFFUSION_NODES[d["name"]], **d)
    filt = _build("filter.", FilterSettings, **_node(cfg, "filter"))
    obs = _build("observe.", ObserveSettings, **_node(cfg, "observe"))
    return TrackSettings(name, body.get("height"), likelihood, diffusion, filt, obs, compile_, profile, native)


def smoothing(cfg) -> SmoothSettings:
    """The ``output.smooth*`` keys as :class:`~mocap_torch.smooth.SmoothSettings` (defaults for a config saved before they existed)."""
    o = cfg.output
    kw = {k: o[k] for k in ("smooth", "smooth_cutoff", "smooth_order") if k in o}
    return _build("output.", SmoothSettings, **kw)


def validate(cfg) -> TrackSettings:
    """Check every value of a composed track config; returns its :func:`settings`, raises :class:`ConfigError` naming the key."""
    out = settings(cfg)
    c = cfg.capture
    if c.preset is not None:
        _build("capture.", check_choice, value=c.preset, allowed=PRESETS, what="preset")
    for k in ("frames", "scene_frames"):
        if c[k] is not None:
            _build("capture.", check_positive, value=c[k], what=k, integer=True)
    if c.start < 0:
        raise ConfigError(f"capture.start must be >= 0, got {c.start}")
    _build("capture.", check_choice, value=c.decode, allowed=("process", "thread"), what="decode")
    _build("", check_choice, value=cfg.device.name, allowed=("cpu", "cuda", "auto"), what="device")
    if cfg.device.threads is not None:
        _build("device.", check_positive, value=cfg.device.threads, what="threads", integer=True)
    if cfg.output.overlay_every < 0:
        raise ConfigError(f"output.overlay_every must be >= 0, got {cfg.output.overlay_every}")
    smoothing(cfg)
    ckpt = getattr(cfg.output, "checkpoint_s", 0.0)
    if not (isinstance(ckpt, (int, float)) and ckpt >= 0 and ckpt == ckpt and ckpt != float("inf")):
        raise ConfigError(f"output.checkpoint_s must be a number of seconds >= 0, got {ckpt!r}")
    ck = getattr(cfg, "check", None)  # None: a config saved before the check existed
    if ck is not None:
        _build("check.", check_positive, value=ck.calibration_frames, what="calibration_frames", integer=True)
        _build("check.", check_range, value=ck.calibration_threshold, lo=0.0, hi=1.0, what="calibration_threshold", lo_open=True, hi_open=True)
    return out
