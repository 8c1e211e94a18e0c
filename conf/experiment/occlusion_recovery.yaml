# @package _global_
# The paper's occlusion experiment: all three scores (PCO), adaptive vs static diffusion,
# seeds {0, 1, 2}, on the generated scene with obstacles (capture.preset=occlusion); 6 jobs.
# metrics.json's recovery_s holds, per occlusion interval, the seconds until the Pelvis
# error stays under 10 cm (null: never). The paper: 0.52 s (Ad) vs 2.08 s (Sd).
#   mocap-track experiment=occlusion_recovery
#   mocap-report outputs/sweeps/occlusion_recovery
defaults:
  - /sweep
  - override /capture: synthetic
  - override /body: paper8
  - override /scores: PCO
  - override /diffusion: adaptive

capture:
  preset: occlusion

hydra:
  sweep:
    dir: outputs/sweeps/occlusion_recovery
    subdir: ${hydra.job.override_dirname}
  sweeper:
    params:
      diffusion: adaptive,static
      seed: 0,1,2
