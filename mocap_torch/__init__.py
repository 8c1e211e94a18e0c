"""mocap_torch: markerless multi-camera 3D human motion capture with a factored particle filter.

Conventions and shape letters are fixed once, in :mod:`mocap_torch.cameras`.
"""

__version__ = "0.1.0"
