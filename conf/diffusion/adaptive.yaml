# Adaptive diffusion (condensation resampling + noise); the paper used 50 particles.
# Builds mocap_torch.filter.AdaptiveDiffusion: its keys (particles, noise, scheme) and defaults are that class's.
defaults:
  - /schema/diffusion/adaptive@_here_
  - _self_
