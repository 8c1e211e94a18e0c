"""Synthetic multi-camera captures: a furnished room, four calibrated cameras, a walking subject.

- :func:`generate`: one capture folder from a config (``conf/synth.yaml`` / :class:`SynthConfig`);
- :func:`cached_scene` / :func:`default_scene`: generated on first use and cached under
  ``cache_dir() / "scenes"``;
- :func:`mosaic`: a 2x2 look at one frame;
- :func:`build_scene`: the scene in memory (cameras, motion, renderer) without writing;
- :func:`read_bvh` / :func:`bvh_motion`: BVH motion files;
- ``mocap-synth``: the command line (:mod:`mocap_torch.synth.cli`).

The folder follows ``dataset-format.md``; see :mod:`mocap_torch.synth.generate` for how it is rendered.
"""

from .bvh import Bvh, bvh_motion, parse_bvh, read_bvh
from .cache import DEFAULT_PRESET, cached_scene, clear_cache, default_scene, scene_name
from .config import SynthConfig, to_config
from .generate import GENERATOR_VERSION, SynthScene, build_scene, config_hash, generate, generate_with_summary, occlusion_intervals
from .mosaic import mosaic, save_mosaic
from .motion import SPEC_JOINTS, Motion, walk_motion
from .presets import PRESETS, Preset, get_preset

__all__ = [
    "generate",
    "generate_with_summary",
    "cached_scene",
    "default_scene",
    "clear_cache",
    "scene_name",
    "DEFAULT_PRESET",
    "mosaic",
    "save_mosaic",
    "build_scene",
    "SynthScene",
    "SynthConfig",
    "to_config",
    "config_hash",
    "occlusion_intervals",
    "GENERATOR_VERSION",
    "PRESETS",
    "Preset",
    "get_preset",
    "Motion",
    "SPEC_JOINTS",
    "walk_motion",
    "Bvh",
    "read_bvh",
    "parse_bvh",
    "bvh_motion",
]
