$schema: "https://json-schema.org/draft/2020-12/schema"
description: subscene workflow configuration
type: object
additionalProperties: false
properties:
  samples: {type: string, description: "sample sheet (TSV, one row per video)"}
  synth:
    type: object
    additionalProperties: false
    properties:
      seed: {type: integer, minimum: 0}
      frames: {type: integer, minimum: 2}
      size: {type: string, pattern: "^[0-9]+x[0-9]+$"}
      multi_frames: {type: integer, minimum: 2}
      multi_size: {type: string, pattern: "^[0-9]+x[0-9]+$"}
      fps: {type: number, exclusiveMinimum: 0}
    required: [seed, frames, size, multi_frames, multi_size, fps]
  detect:
    type: object
    additionalProperties: false
    properties:
      backend: {enum: [coco-ssd, tf-zoo, onnx, trained, motion, file]}
      model: {type: string}
      config: {type: string}
      classes: {type: array, items: {type: [string, integer]}}
      score: {type: [number, 'null'], minimum: 0, maximum: 1}
      nms: {type: number, minimum: 0, maximum: 1}
      stride: {type: integer, minimum: 1}
    required: [backend, nms, stride]
  train_detector:
    type: object
    additionalProperties: false
    default: {}
    properties:
      steps: {type: integer, minimum: 1, default: 450}
      time_limit: {type: number, minimum: 0, default: 0}
      batch: {type: integer, minimum: 1, default: 16}
      input_size:
        type: array
        items: {type: integer, minimum: 32, multipleOf: 8}
        minItems: 2
        maxItems: 2
        default: [320, 240]
      seed: {type: integer, default: 0}
      frame_step: {type: integer, minimum: 1, default: 2}
  track:
    type: object
    additionalProperties: false
    properties:
      max_age: {type: integer, minimum: 1}
      n_init: {type: integer, minimum: 1}
      max_iou_distance: {type: number, minimum: 0, maximum: 1}
      max_cosine_distance: {type: number, minimum: 0, maximum: 2}
      nn_budget: {type: integer, minimum: 1}
      appearance: {type: boolean}
    required: [max_age, n_init, max_iou_distance, max_cosine_distance, nn_budget, appearance]
  merge:
    type: object
    additionalProperties: false
    properties:
      gaps: {type: array, items: {type: integer, minimum: 0}, minItems: 1}
      iou: {type: number, exclusiveMinimum: 0, maximum: 1}
    required: [gaps, iou]
  objects:
    type: object
    additionalProperties: false
    properties:
      min_frames: {type: integer, minimum: 2}
      classes: {type: array, items: {type: string, minLength: 1}, default: []}
      exclude: {type: array, items: {type: string, minLength: 1}, default: [person]}
    required: [min_frames]
  mask:
    type: object
    additionalProperties: false
    properties:
      samples: {type: integer, minimum: 2}
      controlled_samples:
        description: "views per object of a controlled video (the reference clouds); null = samples"
        type: [integer, "null"]
        minimum: 2
      pad: {type: number, minimum: 0, maximum: 2}
      refine: {enum: [none, static, grabcut]}
      adaptive: {type: number, minimum: 0, maximum: 1, default: 0.5}
    required: [samples, pad, refine]
  reconstruct:
    type: object
    additionalProperties: false
    properties:
      engines: {type: array, items: {enum: [incremental, global]}, minItems: 1}
      matcher: {enum: [auto, sequential, exhaustive]}
      camera_model: {type: string}
      known_intrinsics: {type: boolean}
      max_features: {type: integer, minimum: 512}
      dense: {enum: [auto, cuda, cpu, none]}
      extra:
        description: "pycolmap settings SECTION.KEY: VALUE (subscene reconstruct --colmap-option), or a string of further subscene reconstruct options"
        type: [object, string]
        additionalProperties: {type: [number, string, boolean]}
        default: {}
    required: [engines, matcher, camera_model, known_intrinsics, max_features, dense]
  scale:
    type: object
    additionalProperties: false
    properties:
      holdout: {type: string}
    required: [holdout]
  evaluate:
    type: object
    additionalProperties: false
    properties:
      model: {enum: [ls, quadric, none]}
      k: {type: integer, minimum: 3}
    required: [model, k]
required: [samples, synth, detect, track, merge, objects, mask, reconstruct, scale, evaluate]
