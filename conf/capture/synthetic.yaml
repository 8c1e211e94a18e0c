# A generated scene: capture=synthetic capture.preset=home|occlusion|open
path: null
preset: occlusion
scene_seed: 0
