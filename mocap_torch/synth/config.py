"""The synthetic scene's settings: one frozen-by-convention dataclass tree, the schema of ``conf/synth.yaml``.

Every length is in metres, every angle in the unit its name says, the world
frame is the package's (``mocap_torch.cameras``: Z up, floor at z = 0).
Fields left ``None`` take the preset's value (:mod:`mocap_torch.synth.presets`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, is_dataclass
from typing import Any, List, Mapping, Optional

__all__ = [
    "RoomConfig",
    "RigConfig",
    "BodyConfig",
    "WalkConfig",
    "MotionConfig",
    "ObstacleConfig",
    "BystanderConfig",
    "RenderConfig",
    "OcclusionConfig",
    "SynthConfig",
    "to_config",
    "config_dict",
]


@dataclass
class RoomConfig:
    """The room: a box ``[0, size[0]] x [0, size[1]] x [0, size[2]]``."""

    size: List[float] = field(default_factory=lambda: [7.0, 6.0, 2.6])


@dataclass
class RigConfig:
    """Four cameras in the upper corners, looking at ``target``; intrinsics drawn from ``seed``.

    The ranges are for 640x480 images; other image sizes scale the camera
    matrix. Distortion is radial only (p1 = p2 = 0).
    """

    height: float = 2.4  # camera centre above the floor
    inset: float = 0.25  # distance of the camera centre from both walls of its corner
    target: List[float] = field(default_factory=lambda: [3.5, 3.0, 0.5])
    fx: List[float] = field(default_factory=lambda: [505.0, 555.0])
    principal_offset: float = 6.0  # |cx - centre|, |cy - centre| at most, pixels
    k1: List[float] = field(default_factory=lambda: [-0.1, -0.05])
    k2: List[float] = field(default_factory=lambda: [0.0, 0.02])
    jitter: float = 0.05  # position jitter (m); the target moves 4x as much
    seed: int = 7  # the rig's own seed: the same cameras whatever the scene's seed


@dataclass
class BodyConfig:
    """The drawn subject (and the procedural walk's skeleton): height, girth and proportions.

    Radii are those of a 1.75 m adult times ``girth * height / 1.75``. For the
    procedural walk, ``height`` is the standing height and the ``*_scale``
    factors stretch one segment group against Winter's anthropometric table:
    ``leg_scale`` and ``arm_scale`` as before (legs longer means a shorter
    torso, same height); the per-bone factors ``thigh_scale``, ``shin_scale``,
    ``torso_scale`` (hip-joint line to the base of the neck), ``upper_arm_scale``
    and ``forearm_scale`` multiply their bone, and then the whole figure is
    scaled to ``height``.

    For a BVH motion (``motion.bvh``), ``height`` is not used (``motion.height``
    is the subject's height there) and the length factors retarget the file's
    skeleton (:mod:`mocap_torch.synth.retarget`): each bone keeps its per-frame
    direction and gets its length times ``thigh_scale`` (times ``leg_scale``),
    ``shin_scale`` (times ``leg_scale``), ``torso_scale``, ``upper_arm_scale``
    (times ``arm_scale``), ``forearm_scale`` (times ``arm_scale``); ``hip_scale``
    and ``shoulder_scale`` scale the widths between the hip and shoulder joints.
    ``head_scale`` is the head sphere's radius factor in both cases. All 1.0: the
    file's own skeleton, untouched.
    """

    height: float = 1.75
    girth: float = 1.0
    leg_scale: float = 1.0
    arm_scale: float = 1.0
    shoulder_scale: float = 1.0
    hip_scale: float = 1.0
    head_scale: float = 1.0
    thigh_scale: float = 1.0
    shin_scale: float = 1.0
    torso_scale: float = 1.0
    upper_arm_scale: float = 1.0
    forearm_scale: float = 1.0
    shirt: List[float] = field(default_factory=lambda: [200.0, 60.0, 50.0])
    shirt_stripes: List[float] = field(default_factory=lambda: [235.0, 225.0, 200.0])
    stripe_period: float = 0.07  # metres along the spine; 0: no stripes
    trousers: List[float] = field(default_factory=lambda: [45.0, 60.0, 110.0])
    skin: List[float] = field(default_factory=lambda: [215.0, 165.0, 135.0])
    hair: List[float] = field(default_factory=lambda: [55.0, 38.0, 28.0])
    shoes: List[float] = field(default_factory=lambda: [40.0, 38.0, 36.0])


@dataclass
class WalkConfig:
    """The procedural walk: a path of waypoints with rounded turns, stops, a speed profile and a gait.

    ``path`` and ``stops`` left None take the preset's. A stop is
    ``[waypoint index, seconds]``; the last waypoint is always a stop (the
    subject then stands until the end).
    """

    speed: float = 1.1  # cruise speed, m/s
    cadence: float = 1.8  # steps per second at cruise speed
    accel: float = 0.9  # m/s^2, speeding up and slowing down
    lateral_accel: float = 0.9  # m/s^2: speed in a turn of radius r is at most sqrt(lateral_accel * r)
    turn_radius: float = 0.55
    start_moving: bool = True  # start at cruise speed (False: from standing)
    path: Optional[List[List[float]]] = None
    stops: Optional[List[List[float]]] = None
    variation: float = 0.03  # seeded relative variation of speed and cadence


@dataclass
class MotionConfig:
    """Where the motion comes from: the procedural walk, or a BVH file when ``bvh`` is set.

    A BVH is parsed in full (hierarchy, offsets, each joint's channel order),
    scaled by ``units`` (metres per BVH unit), turned from Y up to Z up
    (world = (x, -z, y) of the BVH), resampled to the scene's fps from
    ``start`` seconds on, turned by ``yaw`` degrees about +z (None: the walk's
    main direction along +x) and, with ``centre``, moved so that the middle of
    its ground track is at ``position`` (None: the room's centre). ``frames``
    left None takes the whole file.

    ``height`` (None: the file's own size) scales the retargeted figure
    uniformly (about its ground track's middle, on the floor) so that the
    subject's height, as ``scene.toml`` reports it (the 90th percentile over the
    frames of the head top's height above the floor), is ``height`` metres. The
    body's length factors (:class:`BodyConfig`) apply first, so they are
    proportions against that height.
    """

    bvh: Optional[str] = None
    units: float = 1.0
    start: float = 0.0
    centre: bool = True
    position: Optional[List[float]] = None
    yaw: Optional[float] = None
    head_length: float = 0.16  # head joint (skull base) to the top of the head when the file stops short
    height: Optional[float] = None  # metres: the subject's height after retargeting; None: the file's


@dataclass
class ObstacleConfig:
    """A box on the floor, as ``scene.toml`` writes it, plus how it is drawn."""

    center: List[float] = field(default_factory=lambda: [0.0, 0.0, 0.5])
    size: List[float] = field(default_factory=lambda: [1.0, 1.0, 1.0])
    yaw: float = 0.0
    style: str = "box"  # wardrobe | bookcase | table | sofa | box


@dataclass
class BystanderConfig:
    """A second person who stands in the room while the subject moves: drawn in the frames (in
    front of or behind the subject and the furniture), absent from the plates, the true masks
    and the ground truth, as a bystander in a real recording is. ``position`` None: nobody.

    They stand (the procedural walker's standing pose, their own height and girth), facing
    ``yaw`` degrees about +z (None: the room's centre), and cast no shadow.
    """

    position: Optional[List[float]] = None  # [x, y] metres on the floor; None: no bystander
    yaw: Optional[float] = None
    height: float = 1.70
    girth: float = 1.05
    shirt: List[float] = field(default_factory=lambda: [70.0, 120.0, 80.0])
    trousers: List[float] = field(default_factory=lambda: [80.0, 70.0, 60.0])


@dataclass
class RenderConfig:
    """Image formation: lighting, shadow, vignette, flicker and sensor noise (8-bit levels)."""

    ambient: float = 0.6
    light: List[float] = field(default_factory=lambda: [0.3, 0.45, 1.0])  # direction towards the light
    diffuse: float = 0.45
    shadow: float = 0.6  # darkening of the floor right under the subject
    vignette: float = 0.18  # darkening at the image corners
    flicker: float = 0.03  # per-frame, per-camera brightness factor in [1 - flicker, 1 + flicker]
    noise: float = 2.0  # sensor (luminance) noise standard deviation, levels, the same in R, G and B
    chroma_noise: float = 0.0  # per-channel noise on top, levels (makes the PNGs larger and slower)


@dataclass
class OcclusionConfig:
    """How ``scene.toml``'s occlusion intervals are found: maximal runs of at least
    ``min_frames`` frames in which at least ``min_cameras`` cameras see less than
    ``max_fraction`` of the subject's pixels (visible / drawn without obstacles)."""

    min_frames: int = 5
    min_cameras: int = 2
    max_fraction: float = 0.35


@dataclass
class SynthConfig:
    """One synthetic capture (the schema of ``conf/synth.yaml``)."""

    out: Optional[str] = None
    preset: str = "home"
    frames: Optional[int] = None
    seed: int = 0
    fps: float = 30.0
    width: int = 640
    height: int = 480
    masks: bool = False
    background: bool = True
    overwrite: bool = False
    obstacles: Optional[List[ObstacleConfig]] = None
    room: RoomConfig = field(default_factory=RoomConfig)
    rig: RigConfig = field(default_factory=RigConfig)
    body: BodyConfig = field(default_factory=BodyConfig)
    walk: WalkConfig = field(default_factory=WalkConfig)
    motion: MotionConfig = field(default_factory=MotionConfig)
    render: RenderConfig = field(default_factory=RenderConfig)
    occlusion: OcclusionConfig = field(default_factory=OcclusionConfig)
    bystander: BystanderConfig = field(default_factory=BystanderConfig)


def _build(cls, data: Mapping[str, Any]):
    """A dataclass from a (nested) mapping; unknown keys raise with the known ones listed."""
    known = {f.name: f for f in fields(cls)}
    unknown = [k for k in data if k not in known]
    if unknown:
        raise ValueError(f"unknown {cls.__name__} key(s) {unknown}; known: {sorted(known)}")
    kwargs = {}
    for name, value in data.items():
        default = getattr(cls(), name) if name in known else None
        if is_dataclass(default) and isinstance(value, Mapping):
            kwargs[name] = _build(type(default), value)
        elif name == "obstacles" and value is not None:
            kwargs[name] = [v if isinstance(v, ObstacleConfig) else _build(ObstacleConfig, v) for v in value]
        else:
            kwargs[name] = value
    return cls(**kwargs)


def _merge(base: dict, over: Mapping[str, Any]) -> dict:
    out = dict(base)
    for k, v in over.items():
        if "." in k:
            head, rest = k.split(".", 1)
            out[head] = _merge(out.get(head) or {}, {rest: v})
        elif isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out


def config_dict(cfg: SynthConfig) -> dict:
    """The config as plain nested dicts and lists (JSON-able)."""
    return asdict(cfg)


def to_config(cfg: Any = None, **overrides) -> SynthConfig:
    """A :class:`SynthConfig` from a SynthConfig, a mapping (nested or dotted keys), an OmegaConf
    ``DictConfig`` or None, with ``overrides`` (nested or dotted keys, e.g. ``body={"girth": 1.2}``
    or ``**{"walk.speed": 1.3}``) applied on top."""
    if cfg is None:
        data: dict = {}
    elif isinstance(cfg, SynthConfig):
        data = asdict(cfg)
    else:
        try:
            from omegaconf import DictConfig, OmegaConf

            if isinstance(cfg, DictConfig):
                cfg = OmegaConf.to_container(cfg, resolve=True)
        except ImportError:  # pragma: no cover
            pass
        if not isinstance(cfg, Mapping):
            raise TypeError(f"expected a SynthConfig, a mapping or None, got {type(cfg).__name__}")
        data = dict(cfg)
    data.pop("hydra", None)
    data = _merge(_merge({}, data), overrides)
    return _build(SynthConfig, data)
