# @package _global_
# The paper's Tables I-III: scores {PCO, PC, PO} x diffusion {adaptive (Ad), static (Sd)}
# x seeds {0, 1, 2} on the embedded default scene (18 jobs).
#   mocap-track experiment=paper_ablation                      # serial
#   mocap-track experiment=paper_ablation hydra/launcher=joblib hydra.launcher.n_jobs=2 device.threads=1
#   mocap-report outputs/sweeps/paper_ablation                  # the tables
# A rerun resumes: jobs whose folder holds complete results of the same config are skipped.
defaults:
  - /sweep
  - override /capture: default
  - override /body: paper8
  - override /scores: PCO
  - override /diffusion: adaptive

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
    dir: outputs/sweeps/paper_ablation
    subdir: ${hydra.job.override_dirname}
  sweeper:
    params:
      scores: PCO,PC,PO
      diffusion: adaptive,static
      seed: 0,1,2
