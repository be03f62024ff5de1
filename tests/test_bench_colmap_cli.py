"""bench/bench_colmap_cli.py without COLMAP: its flag tables still name pycolmap settings (a
pycolmap upgrade that renames one would otherwise pass COLMAP a wrong value or crash the
bench), and a missing COLMAP is a clear message."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

from subscene.reconstruction.options import ReconstructOptions
from subscene.reconstruction.sfm.settings import colmap_settings

BENCH = Path(__file__).resolve().parents[1] / "bench" / "bench_colmap_cli.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_colmap_cli", BENCH)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up by name
    spec.loader.exec_module(module)
    yield module
    del sys.modules[spec.name]


def test_every_flag_reads_a_pycolmap_setting(bench, tmp_path):
    settings = colmap_settings(ReconstructOptions(max_features=16384, threads=2), None, tmp_path)
    tables = (bench.EXTRACTOR_FLAGS, bench.MATCHER_FLAGS, bench.EXHAUSTIVE_FLAGS,
              bench.SEQUENTIAL_FLAGS, bench.MAPPER_FLAGS)
    for table in tables:
        for flag, path in table.items():
            value = bench._flag_value(bench._get(settings, path))
            assert value and not value.startswith("<"), (flag, path, value)
    assert bench._flag_value(bench._get(settings, "extraction.sift.max_num_features")) == "16384"


def test_missing_colmap_says_how_to_install(bench, tmp_path):
    with pytest.raises(SystemExit, match="apt-get install -y colmap"):
        bench.main(["--subscene", str(tmp_path), "--colmap", str(tmp_path / "no-colmap")])
