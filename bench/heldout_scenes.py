"""The held-out scenes: generated worlds the demo never uses, split by seed into a tuning half
and a test half.

Thresholds (detector training, merge, masking, mapping) may be chosen on the TUNING half only;
every figure a note or docs/ reports comes from the TEST half. The split is by scene seed, so a
scene seed (background, placement, start angles) and the texture seed derived from it never
appear in both halves. The demo itself uses scene seed None and texture seed 0, which is in
neither half.

    from heldout_scenes import scenes
    for s in scenes("test"): ...   # each a Scene: kind, objects, synth options, name
"""

from __future__ import annotations

import itertools
from dataclasses import asdict, dataclass, field

SUBJECTS = ("truck", "car", "airplane", "banana", "broccoli")

# Scene seeds of each half. Even and odd hundreds keep them apart when a half grows.
TUNING_SEEDS = tuple(range(100, 110))
TEST_SEEDS = tuple(range(200, 210))
HALVES = {"tuning": TUNING_SEEDS, "test": TEST_SEEDS}

# What the demo fixes and the held-out scenes vary, cycled through by seed so every half
# covers every value (elevation 10-35 degrees, fill 0.25-0.6, turntable speed).
ELEVATIONS = (10.0, 16.0, 22.0, 28.0, 35.0)
FILLS = (0.25, 0.3, 0.4, 0.5, 0.6)
REVOLUTIONS = (0.75, 1.0, 1.5)
# Multi scenes: frames the panel hides the last object (4-40) and frames it is out of view
# after its exit (5-30), cycled so each half has every length.
OCCLUSIONS = (4, 8, 15, 25, 40)
EXITS = (5, 10, 15, 20, 30)
# Per half one three-object scene and one with two look-alike vehicles (the same subject,
# two texture seeds), on these positions of the half's seeds.
THREE = (4, ("broccoli", "truck", "airplane"))
LOOKALIKE = (7, ("truck", "truck"))
LOOKALIKE_SEED_OFFSET = 50  # the second look-alike's texture seed: 1150-1159 tuning, 1250-


@dataclass(frozen=True)
class Scene:
    """One generated video: ``subscene synth --kind KIND --object OBJECTS`` plus ``options``."""

    half: str
    kind: str
    objects: tuple[str, ...]
    scene_seed: int
    texture_seed: int
    options: dict = field(default_factory=dict)

    @property
    def name(self) -> str:
        return f"{self.half}-{self.kind}-{'+'.join(self.objects)}-s{self.scene_seed}"

    def synth_args(self) -> list[str]:
        """Arguments of ``subscene synth`` (without --out)."""
        args = ["--kind", self.kind, "--object", ",".join(self.objects),
                "--seed", str(self.texture_seed), "--scene-seed", str(self.scene_seed)]
        for key, value in self.options.items():
            args += [f"--{key.replace('_', '-')}", str(value)]
        return args

    def as_row(self) -> dict:
        row = asdict(self)
        row["objects"] = "+".join(self.objects)
        row.update(row.pop("options"))
        return {"scene": self.name, **row}


def _pick(values: tuple, seed: int, salt: int):
    return values[(seed + salt) % len(values)]


def _multi_options(i: int) -> dict:
    return {"elevation": _pick(ELEVATIONS, i, 1), "occlusion": _pick(OCCLUSIONS, i, 0),
            "exit": _pick(EXITS, i, 2)}


def scenes(half: str, kinds: tuple[str, ...] = ("uncontrolled", "orbit", "multi")) -> list[Scene]:
    """The scenes of one half: per seed one uncontrolled and one orbit video of a subject, and
    multi videos that together cover every pair of the five subjects in each half, occlusions
    by the panel of 4-40 frames and exits of 5-30 frames, plus one three-object scene and one
    of two look-alike trucks."""
    if half not in HALVES:
        raise ValueError(f"half must be one of {', '.join(HALVES)}, got {half!r}")
    seeds = HALVES[half]
    out: list[Scene] = []
    pairs = list(itertools.combinations(SUBJECTS, 2))
    for i, seed in enumerate(seeds):
        texture = 1000 + seed
        subject = SUBJECTS[i % len(SUBJECTS)]
        single = {"elevation": _pick(ELEVATIONS, i, 0), "fill": _pick(FILLS, i, 2),
                  "revolutions": _pick(REVOLUTIONS, i, 1)}
        if "uncontrolled" in kinds:
            out.append(Scene(half, "uncontrolled", (subject,), seed, texture, single))
        if "orbit" in kinds:
            out.append(Scene(half, "orbit", (SUBJECTS[(i + 2) % len(SUBJECTS)],), seed, texture,
                             {"elevation": _pick(ELEVATIONS, i, 3)}))
        if "multi" in kinds:
            out.append(Scene(half, "multi", pairs[i % len(pairs)], seed, texture,
                             _multi_options(i)))
    if "multi" in kinds:
        for i, objects, extra in (
                (THREE[0], THREE[1], {}),
                (LOOKALIKE[0], LOOKALIKE[1], {"object_seeds": f"{1000 + seeds[LOOKALIKE[0]]},"
                                              f"{1000 + seeds[LOOKALIKE[0]] + LOOKALIKE_SEED_OFFSET}"})):
            out.append(Scene(half, "multi", objects, seeds[i], 1000 + seeds[i],
                             {**_multi_options(i + 1), **extra}))
    return out
