# @package _global_
# An Optuna (TPE) search over the three temperatures, minimising the mean 3D Pelvis error
# in cm (the value mocap-track's task function returns; metrics.json's
# joints_cm.Pelvis.mean). PCO with adaptive diffusion, seed 0, on the default scene; each
# temperature from a quarter to four times its default in mocap_torch.scores.Temperatures.
#   mocap-track experiment=temperature_search
#   mocap-track experiment=temperature_search hydra.sweeper.n_trials=60 hydra/launcher=joblib hydra.launcher.n_jobs=2 device.threads=1
# The best parameters are written to outputs/sweeps/temperature_search/optimization_results.yaml.
# Trials are numbered folders; a rerun with the same sampler seed proposes the same first
# trials, so the finished ones are skipped (resume) and their stored errors reused.
defaults:
  - /sweep
  - override /capture: default
  - override /scores: PCO
  - override /diffusion: adaptive
  - override /hydra/sweeper: optuna
  - override /hydra/sweeper/sampler: tpe

seed: 0

hydra:
  sweep:
    dir: outputs/sweeps/temperature_search
    subdir: ${hydra.job.num}
  sweeper:
    direction: minimize
    study_name: temperature_search
    storage: null
    n_trials: 30
    n_jobs: 2          # trials handed to the launcher at a time (run them in parallel with hydra/launcher=joblib)
    sampler:
      seed: 0
    params:
      temperatures.P: tag(log, interval(0.075, 1.2))
      temperatures.C: tag(log, interval(0.25, 4.0))
      temperatures.O: tag(log, interval(0.0125, 0.2))
