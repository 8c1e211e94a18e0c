# @package _global_
# The person model's two uses (issue #15): the 2D keypoint score K (PCO vs PCOK) and its
# silhouettes (background difference vs person model), x diffusion {adaptive, static},
# seed 0, on the embedded default scene; 8 jobs. Needs the optional extra:
# pip install -e ".[person]". The model runs once per capture (cached beside each run
# and in $MOCAP_TORCH_CACHE/person/, so the jobs share it).
#   mocap-track experiment=keypoint_ablation
#   mocap-track experiment=keypoint_ablation hydra.sweeper.params.temperatures.K=0.25,0.5,1.0   # and K's temperature
#   mocap-report outputs/sweeps/keypoint_ablation
defaults:
  - /sweep
  - override /capture: default
  - override /body: paper8
  - override /scores: PCO
  - override /diffusion: adaptive

seed: 0

hydra:
  sweep:
    dir: outputs/sweeps/keypoint_ablation
    subdir: ${hydra.job.override_dirname}
  sweeper:
    params:
      scores: PCO,PCOK
      observe.silhouette: background,person
      diffusion: adaptive,static
