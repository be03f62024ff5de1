# Real footage end to end (tests/test_real_footage.py): 120 frames of OpenCV's box.mp4 (Debian
# opencv-doc), a printed biscuit box moved and turned by hand in front of a still camera.
# The test writes the cut and the sample sheet into its work folder and sets detect.backend.
samples: real_footage.tsv
synth:
  seed: 0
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
  score: null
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
  min_frames: 40
mask:
  samples: 24
  pad: 0.1
  refine: static
reconstruct:
  engines: [incremental]
  matcher: sequential
  camera_model: SIMPLE_RADIAL
  known_intrinsics: false
  max_features: 4096
  dense: none
scale:
  holdout: ""
evaluate:
  model: ls
  k: 12
