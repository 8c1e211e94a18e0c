# Adaptive diffusion (condensation resampling + noise); the paper used 50 particles.
name: adaptive
particles: 50
noise: 0.5
scheme: systematic
