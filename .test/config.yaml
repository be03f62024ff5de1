# Tiny configuration for the end-to-end test: small generated scenes, few frames.
samples: .test/samples.tsv
synth:
  seed: 1
  frames: 48
  size: 480x360
  multi_frames: 60
  multi_size: 320x180
  fps: 30
detect:
  backend: motion
  model: ""
  config: ""
  classes: []
  score: null         # null = the backend's default (0.5 COCO models, 0.25 onnx, 0 motion)
  nms: 0.5
  stride: 1
track:
  max_age: 30
  n_init: 3
  max_iou_distance: 0.7
  max_cosine_distance: 0.2
  nn_budget: 50
  appearance: true
merge:
  gaps: [0, 1, 2, 5, 10]
  iou: 0.5
objects:
  min_frames: 10
mask:
  samples: 24
  pad: 0.1
  refine: static
reconstruct:
  engines: [incremental]
  matcher: sequential
  camera_model: SIMPLE_RADIAL
  known_intrinsics: false
  max_features: 8192
  dense: none
  extra: {}
scale:
  holdout: ""
evaluate:
  model: ls
  k: 12
