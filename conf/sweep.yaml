# @package _global_
# What every experiment sweep shares: job folders named by the overrides that
# change results (not by the ones that only say how to run or what to write),
# and no per-job overlays or progress bars. Experiments include it with
#   defaults: [/sweep, ...]
hydra:
  mode: MULTIRUN
  job:
    config:
      override_dirname:
        exclude_keys: [experiment, resume, device.threads, output.progress, output.plots, output.overlay_every, hydra.launcher.n_jobs]

output:
  overlay_every: 0
  progress: false
