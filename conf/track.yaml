# mocap-track: track a capture folder (or the embedded default scene).
# Groups: capture, body, scores, diffusion, device. Everything else is a key of
# mocap_torch.config.TrackConfig, overridable on the command line.
defaults:
  - track_schema
  - capture: default
  - body: paper8
  - scores: PCO
  - diffusion: adaptive
  - device: cpu
  - _self_
  - experiment: null

seed: 0

hydra:
  run:
    dir: outputs/track/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
