"""Reading and writing the capture folder of ``dataset-format.md``.

- :func:`load_capture` / :class:`Capture`: a checked capture, frames streamed on demand;
- :class:`CaptureWriter`: writes the same layout;
- :func:`read_calibration` / :func:`write_calibration`: ``calibration.toml``;
- :func:`read_scene` / :func:`write_scene`: ``scene.toml``;
- :func:`read_trc` / :func:`write_trc`: OpenSim ``.trc`` trajectories.

Every problem with a file is a :class:`mocap_torch.errors.CaptureError` naming it.
"""

from ..errors import CaptureError
from .calibration import CameraCalibration, read_calibration, write_calibration
from .reader import Capture, FrameBatch, load_capture
from .scene import Obstacle, Occlusion, Scene, read_scene, write_scene
from .trc import Trc, read_trc, write_trc
from .video import VIDEO_EXTENSIONS
from .writer import CaptureWriter

__all__ = [
    "CaptureError",
    "CameraCalibration",
    "read_calibration",
    "write_calibration",
    "Obstacle",
    "Occlusion",
    "Scene",
    "read_scene",
    "write_scene",
    "Trc",
    "read_trc",
    "write_trc",
    "Capture",
    "CaptureWriter",
    "FrameBatch",
    "load_capture",
    "VIDEO_EXTENSIONS",
]
