# Static diffusion (deterministic interval exploration): particles = N survivors x K points; the paper used 200.
# Builds mocap_torch.filter.StaticDiffusion: its keys (particles, points, span) and defaults are that class's.
defaults:
  - /schema/diffusion/static@_here_
  - _self_
