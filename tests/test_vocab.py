"""One vocabulary: the words the stages, the rule files and the sample sheet share."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from subscene.cli import build_parser
from subscene.core import vocab
from subscene.core.errors import ConfigError
from subscene.reconstruction.reconstruct import variant_inputs

REPO = Path(__file__).resolve().parents[1]


def _args(*argv: str):
    return build_parser("reconstruct").parse_args(["reconstruct", *argv, "--out", "x"])


@pytest.mark.parametrize(("variant", "images", "masks", "occluders", "cut_margin"), [
    ("raw", "raw", None, None, 0.0),
    ("masked", "images", None, "occluders.png", None),
    ("masked_colmap", "raw", "masks", "occluders.png", 0.0),
    ("controlled", "raw", None, None, 0.0),
])
def test_a_variant_picks_its_own_folders(tmp_path, variant, images, masks, occluders, cut_margin):
    """What the workflow's rule used to spell per variant, the variant now says itself."""
    got_images, got_masks, overrides = variant_inputs(_args(str(tmp_path), "--variant", variant))
    assert got_images == tmp_path / images
    assert got_masks == (tmp_path / masks if masks else None)
    assert overrides.get("occluders") == (tmp_path / occluders if occluders else None)
    assert overrides.get("cut_margin") == cut_margin


def test_explicit_options_win_over_the_variant(tmp_path):
    _, _, overrides = variant_inputs(_args(str(tmp_path), "--variant", "raw", "--cut-margin", "3"))
    assert "cut_margin" not in overrides
    with pytest.raises(ConfigError, match="--masks"):
        variant_inputs(_args(str(tmp_path), "--variant", "masked", "--masks", str(tmp_path)))


def test_without_a_variant_the_images_are_as_given(tmp_path):
    assert variant_inputs(_args(str(tmp_path))) == (tmp_path, None, {})


def test_sample_sheet_roles_are_the_vocabulary():
    schema = yaml.safe_load((REPO / "workflow" / "schemas" / "samples.schema.yaml").read_text())
    assert tuple(schema["properties"]["role"]["enum"]) == vocab.ROLES


def test_generated_kinds_and_record_words_come_from_the_vocabulary():
    from subscene.report.record import ENGINES, SCENE_KINDS
    from subscene.synth.scenes import KINDS

    assert KINDS == vocab.SYNTH_KINDS and set(KINDS) <= set(vocab.ROLES)
    assert (ENGINES, SCENE_KINDS) == (vocab.ENGINES, vocab.ROLES)
    assert set(vocab.RECORD_VARIANTS) == set(vocab.VARIANTS) | {"reference"}
