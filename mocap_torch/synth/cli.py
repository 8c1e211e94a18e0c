"""``mocap-synth``: write a synthetic capture folder (a Hydra app on ``conf/synth.yaml``).

Usage::

    mocap-synth out=DIR preset=home|occlusion|open frames=N seed=S
    mocap-synth out=DIR motion.bvh=FILE motion.units=0.056444
    mocap-synth out=DIR preset=open body.girth=1.2 masks=true width=320 height=240

It writes nothing but the capture folder: no ``outputs/``, no ``.hydra/``, no log.
"""

from __future__ import annotations

import sys
import time

import hydra
from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig

from ..paths import config_dir
from .config import SynthConfig, to_config

ConfigStore.instance().store(name="synth_schema", node=SynthConfig)


def run(cfg: DictConfig) -> int:
    from .generate import generate_with_summary
    from .presets import PRESETS, get_preset

    try:
        get_preset(cfg.preset)
    except ValueError as e:
        print(f"mocap-synth: {e}", file=sys.stderr)
        return 2
    if not cfg.out:
        print("mocap-synth: say where to write: out=DIR", file=sys.stderr)
        return 2
    c = to_config(cfg)
    t0 = time.perf_counter()
    try:
        out, summary = generate_with_summary(c, progress=True)
    except (FileExistsError, ValueError, FileNotFoundError) as e:
        print(f"mocap-synth: {e}", file=sys.stderr)
        return 2
    dt = time.perf_counter() - t0
    scene = summary["scene"]
    W, H = scene.size
    occ = ", ".join(f"[{a}, {b})" for a, b in summary["occlusions"]) or "none"
    print(
        f"wrote {out}: {scene.n_frames} frames x {len(scene.cameras)} cameras at {W}x{H}, "
        f"preset {c.preset} ({PRESETS[c.preset].description}), motion "
        f"{c.motion.bvh or 'procedural walk'}, subject {scene.motion.height:.2f} m"
    )
    print(f"occlusion intervals: {occ}")
    print(f"time taken: {dt:.1f} s ({summary['static_seconds']:.1f} s for the static room)")
    return 0


@hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="synth")
def _main(cfg: DictConfig) -> None:
    code = run(cfg)
    if code:
        sys.exit(code)


def main() -> None:
    _main()


if __name__ == "__main__":
    main()
