"""Synthetic turntable/orbit scenes with exact ground truth (``subscene synth``).

``generate(kind, out, SynthOptions(...)) -> SceneFiles`` writes the layout of
docs/contracts.md; ``OBJECTS[name].mesh()`` gives an object's ground-truth mesh (mm).
"""

from .generate import DEFAULTS, SceneFiles, SynthOptions, generate, iter_frames
from .objects import OBJECTS, Mesh, ObjectSpec, get_object
from .scenes import KINDS, build_scene

__all__ = ["DEFAULTS", "KINDS", "OBJECTS", "Mesh", "ObjectSpec", "SceneFiles", "SynthOptions",
           "build_scene", "generate", "get_object", "iter_frames"]
