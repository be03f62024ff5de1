"""One source of defaults: config/config.yaml's stage values are the stages' own defaults,
except where a `# demo:` comment on the key's line says why the demo differs."""

from __future__ import annotations

import dataclasses
import importlib
import re
from pathlib import Path

import pytest
import yaml

from subscene.cli import COMMANDS

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "config" / "config.yaml"
SCHEMA = REPO / "workflow" / "schemas" / "config.schema.yaml"

# Config keys spelt differently from the stage's option field (tried in order).
FIELD_NAMES = {
    ("detect", "score"): ("score_threshold",),
    ("detect", "nms"): ("nms_iou",),
    ("mask", "samples"): ("samples", "n_samples"),
}
# Keys that choose what the workflow runs rather than a stage option.
WORKFLOW_KEYS = {("reconstruct", "engines"), ("reconstruct", "known_intrinsics"),
                 ("mask", "controlled_samples"),
                 ("reconstruct", "extra")}
STAGE_SECTIONS = ("detect", "track", "merge", "objects", "mask", "reconstruct", "scale", "evaluate")


def _empty(value: object) -> bool:
    return value is None or value == "" or (isinstance(value, list | tuple) and len(value) == 0)


def _same(config_value: object, default: object) -> bool:
    if _empty(config_value) and _empty(default):
        return True
    if isinstance(default, tuple):
        default = list(default)
    return config_value == default


def _options_class(section: str) -> type:
    """The options dataclass of a stage: the one in its CLI module with most config keys."""
    module = importlib.import_module(COMMANDS[section][0])
    keys = set(yaml.safe_load(CONFIG.read_text())[section])
    candidates = [obj for obj in vars(module).values()
                  if isinstance(obj, type) and dataclasses.is_dataclass(obj)
                  and obj.__name__.endswith("Options")]
    return max(candidates, key=lambda c: len(keys & {f.name for f in dataclasses.fields(c)}))


def _default(cls: type, section: str, key: str) -> object:
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for name in (key, *FIELD_NAMES.get((section, key), ())):
        if name in fields:
            f = fields[name]
            if f.default is not dataclasses.MISSING:
                return f.default
            return f.default_factory()  # type: ignore[misc]
    raise AssertionError(f"config key {section}.{key} matches no field of {cls.__name__}; "
                         "rename it or add it to FIELD_NAMES / WORKFLOW_KEYS in this test")


def _comment(section: str, key: str) -> str:
    """The comment on ``key``'s line inside ``section`` of config.yaml."""
    in_section = False
    for line in CONFIG.read_text().splitlines():
        if re.match(rf"^{section}:", line):
            in_section = True
        elif re.match(r"^\S", line):
            in_section = False
        elif in_section and re.match(rf"^\s+{key}:", line):
            return line.split("#", 1)[1] if "#" in line else ""
    return ""


@pytest.mark.parametrize("section", STAGE_SECTIONS)
def test_config_values_are_the_stage_defaults_or_say_why_not(section: str):
    cls = _options_class(section)
    values = yaml.safe_load(CONFIG.read_text())[section]
    undocumented = []
    for key, value in values.items():
        if (section, key) in WORKFLOW_KEYS:
            continue
        default = _default(cls, section, key)
        if not _same(value, default) and "demo" not in _comment(section, key):
            undocumented.append(f"{section}.{key}: config {value!r}, {cls.__name__} {default!r}")
    assert not undocumented, ("config/config.yaml differs from the stage defaults without a "
                              "'# demo: why' comment: " + "; ".join(undocumented))


def test_schema_defaults_are_the_config_values():
    schema = yaml.safe_load(SCHEMA.read_text())
    config = yaml.safe_load(CONFIG.read_text())
    for section, spec in schema["properties"].items():
        for key, prop in (spec.get("properties") or {}).items():
            if "default" in prop:
                assert _same(config[section][key], prop["default"]), (section, key)


def test_schema_detect_backends_are_the_registered_ones():
    from subscene.detect import BACKENDS

    schema = yaml.safe_load(SCHEMA.read_text())
    assert set(schema["properties"]["detect"]["properties"]["backend"]["enum"]) == set(BACKENDS)
