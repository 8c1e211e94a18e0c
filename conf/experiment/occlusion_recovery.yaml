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

# the paper's tracker: the table's proportions scaled by height, no search for a lost leg, no
# gradient refinement (what we added is measured apart, by scripts/accuracy_suite.py)
body:
  shape: none
filter:
  limb_search: 0
  refine: none
  turn_persist: 1  # O's rule at once, as when the README's tables of this experiment were measured
  predict: none  # the paper's random walk (the default predicts the root's translation since stop 39)
  turn_judge: scores  # the turned set judged by the fused score alone, as when the README's tables were measured

hydra:
  sweep:
    dir: outputs/sweeps/occlusion_recovery
    subdir: ${hydra.job.override_dirname}
  sweeper:
    params:
      diffusion: adaptive,static
      seed: 0,1,2
