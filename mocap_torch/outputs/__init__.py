"""Writers of a run's outputs: trajectory (TRC, C3D; raw beside a smoothed one), uncertainty, states, errors, plots, overlays, video; all atomic."""

from .overlay import VideoWriter, write_overlay
from .plots import plot_errors
from .tables import write_errors, write_json, write_states, write_uncertainty
from .writer import RunWriter, write_background

__all__ = ["RunWriter", "write_background", "VideoWriter", "write_overlay", "plot_errors", "write_errors", "write_json", "write_states", "write_uncertainty"]
