# mocap-synth: write a synthetic capture folder (dataset-format.md).
#   mocap-synth out=DIR preset=home|occlusion|open frames=N seed=S
#   mocap-synth out=DIR motion.bvh=../shared/data/cmu/131_01.bvh motion.units=0.056444
# Every key is a field of mocap_torch.synth.config.SynthConfig (the schema checks
# names and types); null takes the preset's value.
defaults:
  - synth_schema
  - _self_
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none

out: null          # output folder (required)
preset: home       # home | occlusion | open
frames: null       # null: the preset's length (300 at 30 fps) or the whole BVH
seed: 0            # noise, flicker and gait variation (the rig has its own seed)
fps: 30.0
width: 640
height: 480
masks: false       # also write the true masks (masks/); trackers then skip background subtraction
background: true   # background/<cam>.png: the empty room with its own noise
overwrite: false
obstacles: null    # null: the preset's; a list of {center, size, yaw, style} replaces them

room:
  size: [7.0, 6.0, 2.6]

rig:               # four cameras in the upper corners
  height: 2.4
  inset: 0.25
  target: [3.5, 3.0, 0.5]
  fx: [505.0, 555.0]        # at 640x480; other 4:3 sizes scale the camera matrix, other aspects
                            #   (portrait, 16:9) keep square pixels with the short side as 480
  principal_offset: 6.0
  k1: [-0.1, -0.05]
  k2: [0.0, 0.02]
  jitter: 0.05
  seed: 7

body:              # the drawn subject (and the procedural walker's skeleton)
  height: 1.75
  girth: 1.0
  leg_scale: 1.0
  arm_scale: 1.0
  shoulder_scale: 1.0
  hip_scale: 1.0
  head_scale: 1.0
  thigh_scale: 1.0      # per-bone length factors: the walk and a BVH alike (BVH: each bone keeps its
  shin_scale: 1.0       #   per-frame direction, its length is scaled; hip_scale and shoulder_scale
  torso_scale: 1.0      #   scale the widths, leg_scale and arm_scale multiply in); all 1.0: the
  upper_arm_scale: 1.0  #   file's own skeleton
  forearm_scale: 1.0
  shirt: [200.0, 60.0, 50.0]
  shirt_stripes: [235.0, 225.0, 200.0]
  stripe_period: 0.07
  trousers: [45.0, 60.0, 110.0]
  skin: [215.0, 165.0, 135.0]
  hair: [55.0, 38.0, 28.0]
  shoes: [40.0, 38.0, 36.0]

walk:              # the procedural walk (ignored with motion.bvh)
  speed: 1.1
  cadence: 1.8
  accel: 0.9
  lateral_accel: 0.9
  turn_radius: 0.55
  start_moving: true
  path: null       # [[x, y], ...] waypoints; null: the preset's
  stops: null      # [[waypoint index, seconds], ...]; null: the preset's
  variation: 0.03

motion:            # a BVH file instead of the procedural walk
  bvh: null
  units: 1.0       # metres per BVH unit (CMU: 0.056444)
  start: 0.0       # seconds into the file
  centre: true     # move the ground track's middle to `position` (null: the room's centre)
  position: null
  yaw: null        # degrees about +z; null: the walk's main direction along +x
  head_length: 0.16
  height: null     # metres: scale a BVH subject to this height (scene.toml's); null: the file's own size

render:
  ambient: 0.6
  light: [0.3, 0.45, 1.0]
  diffuse: 0.45
  shadow: 0.6
  vignette: 0.18
  flicker: 0.03
  noise: 2.0        # sensor noise, 8-bit levels, shared by R, G, B
  chroma_noise: 0.0 # per-channel noise on top

bystander:         # a second person standing in the room: in the frames, not in the plates, masks or ground truth
  position: null   # [x, y] metres; null: nobody
  yaw: null        # degrees about +z; null: facing the room's centre
  height: 1.70
  girth: 1.05
  shirt: [70.0, 120.0, 80.0]
  trousers: [80.0, 70.0, 60.0]

occlusion:         # how scene.toml's occlusion intervals are found
  min_frames: 5
  min_cameras: 2
  max_fraction: 0.35

hydra:
  run:
    dir: .         # nothing is written there (no .hydra/, no log) and the job does not chdir
  sweep:
    dir: ${oc.env:TMPDIR,/tmp}/mocap_synth_multirun
    subdir: ${hydra.job.num}
  output_subdir: null
  job:
    chdir: false
