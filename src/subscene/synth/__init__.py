"""Synthetic turntable/orbit scenes with exact ground truth (``subscene synth``).

``generate(kind, out, SynthOptions(...)) -> SceneFiles`` renders headless (moderngl, EGL) and
writes the layout of docs/contracts.md; ``OBJECTS[name].mesh()`` gives an object's ground-truth
mesh (mm, origin bottom centre, z up); ``SceneFiles.at(folder)`` finds the files of a scene.

Conventions of the ground truth:
- pixels: OpenCV (centre of the top-left pixel is (0, 0)); camera.json says so in
  ``pixel_convention``; add 0.5 to cx, cy for COLMAP.
- gt.txt boxes: 0-based left/top of the tight box of the object's visible pixels, width/height
  in pixels (right = left + width - 1). visibility = visible pixels / pixels the object would
  cover with nothing in front of it and an unbounded image (occlusion and truncation both
  lower it). Frames where an object has no visible pixel have no row.
- poses.json: T_cam_obj for every object in every frame, also while it is hidden or out of view.
- Same seed and options: byte-identical rendered frames, masks and gt files.
"""

from subscene.synth.generate import DEFAULTS, SceneFiles, SynthOptions, generate, render_frames
from subscene.synth.objects import OBJECTS, Mesh, ObjectSpec, get_object
from subscene.synth.scenes import KINDS, build_scene

__all__ = ["DEFAULTS", "KINDS", "OBJECTS", "Mesh", "ObjectSpec", "SceneFiles", "SynthOptions",
           "build_scene", "generate", "get_object", "render_frames"]
