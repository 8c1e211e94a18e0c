# @package _global_
# A grid over the softmax temperatures of the three scores, 3 values each around the
# defaults of mocap_torch.scores.Temperatures (P 0.3, C 1.0, O 0.05): halved, default,
# doubled (keep the middle values equal to those defaults: a test checks it); 27 jobs, PCO with adaptive diffusion, seed 0, on the default scene.
#   mocap-track experiment=temperature_sweep
#   mocap-report outputs/sweeps/temperature_sweep    # its "Configurations" table ranks them
defaults:
  - /sweep
  - override /capture: default
  - override /scores: PCO
  - override /diffusion: adaptive

seed: 0

hydra:
  sweep:
    dir: outputs/sweeps/temperature_sweep
    subdir: ${hydra.job.override_dirname}
  sweeper:
    params:
      temperatures.P: 0.15,0.3,0.6
      temperatures.C: 0.5,1.0,2.0
      temperatures.O: 0.025,0.05,0.1
