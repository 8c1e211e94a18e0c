# Static diffusion (deterministic interval exploration): particles = N survivors x K points; the paper used 200.
name: static
particles: 200
points: 10
span: 1.0
