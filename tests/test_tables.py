"""Records → tables/figures: NA propagation, cell placement, error arithmetic, outputs written."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from subscene.core.errors import ConfigError, InputError, SubsceneError
from subscene.report import record as record_stage
from subscene.report.layouts import dimension_error_stats_section
from subscene.report.markdown import fmt_np
from subscene.report.orbits import orbit_fit
from subscene.report.paper_tables import dimension_error_stats, dimension_errors
from subscene.report.record import RecordInputs, RecordOptions, write_record
from subscene.report.records import load_record
from subscene.report.tables import build_tables, configure_parser, run_cli

TRUE_DIMS = {"truck": [71.0, 31.0, 26.0], "car": [73.0, 29.0, 31.0]}
MEASURED = {  # (subject, engine) -> L, W, H measured on the reference cloud
    ("truck", "incremental"): [71.04, 28.0, 25.4],
    ("truck", "global"): [73.5, 31.4, 27.5],
    ("car", "incremental"): [70.27, 28.78, 29.15],
    ("car", "global"): [72.1, 29.24, 31.18],
}
SCALE = {"incremental": 25.0, "global": 40.0}
RADIUS_SFM = 4.0


def _write(path: Path, data: dict) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data))
    return path


def _recon(d: Path, engine: str, n_points: int, status: str = "ok", reason: str | None = None) -> Path:
    intr = ({"f": 1500.0, "cx": 640.0, "cy": 360.0, "k": -0.012} if engine == "incremental"
            else {"fx": 1490.0, "fy": 1510.0, "cx": 642.0, "cy": 358.0, "k1": -0.02, "k2": 0.01,
                  "p1": 3e-4, "p2": -2e-4})
    return _write(d / "status.json", {
        "status": status, "reason": reason, "engine": engine, "matcher": "exhaustive",
        "n_images": 40, "n_registered": 0 if status != "ok" else 38, "n_points": n_points,
        "n_points_sparse": n_points // 10, "dense": "cpu-stereo",
        "camera_model": "SIMPLE_RADIAL" if engine == "incremental" else "OPENCV",
        "intrinsics": intr if status == "ok" else {}, "mean_reprojection_error": 0.7,
        "dense_stereo": {"outside_fraction": 0.04} if status == "ok" else None,
        "sparse_outside_fraction": 0.03 if status == "ok" else None,
        "stationary_fraction": 0.02 if status == "ok" else 0.97})


def _cameras(d: Path, n: int = 24) -> Path:
    # a tilted circle: what a still camera looking at a turntable becomes in SfM
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    pts = np.column_stack([RADIUS_SFM * np.cos(t), RADIUS_SFM * np.sin(t), np.zeros(n)])
    tilt = np.deg2rad(20)
    rot = np.array([[1, 0, 0], [0, np.cos(tilt), -np.sin(tilt)], [0, np.sin(tilt), np.cos(tilt)]])
    pts = pts @ rot.T + [1.0, 2.0, 3.0]
    df = pd.DataFrame({"image": [f"{i + 1:06d}.jpg" for i in range(n)], "camera_id": 1,
                       "cx_world": pts[:, 0], "cy_world": pts[:, 1], "cz_world": pts[:, 2]})
    d.mkdir(parents=True, exist_ok=True)
    df.to_csv(d / "cameras.csv", index=False)
    return d / "cameras.csv"


def _scale(d: Path, engine: str) -> Path:
    pairs = [{"name": "length", "used_for": "scale", "true_mm": 71.0, "measured_mm": 71.0,
              "error_mm": 0.0, "error_pct": 0.0, "n_views": 5, "reproj_px": 0.8},
             {"name": "height", "used_for": "holdout", "true_mm": 26.0, "measured_mm": 26.4,
              "error_mm": 0.4, "error_pct": 1.3, "n_views": 4, "reproj_px": 1.1}]
    return _write(d / "scale.json", {"status": "ok", "units": "mm", "scale_factor": SCALE[engine],
                                     "pairs": pairs, "holdout_error_mm": 0.4,
                                     "holdout_error_pct": 1.3})


def _eval(d: Path, mean: float, sd: float, n_points: int, n_ref: int,
          gt: tuple[float, float] | None = None) -> Path:
    """eval.json as `subscene evaluate` writes it; ``gt``: (mean, sd) against the true mesh."""
    data = {"status": "ok", "n_points": n_points, "n_reference": n_ref, "o2s": n_ref / n_points,
            "mean": mean, "sd": sd, "units": "mm", "registration": {"fitness": 0.9, "rmse": 0.5},
            "near_fraction": 0.97, "coverage_fraction": 0.88}
    if gt is not None:
        data.update(status_gt="ok", reason_gt="", mean_gt=gt[0], sd_gt=gt[1])
    return _write(d / "eval.json", data)


def _gt(d: Path, subject: str | None = None) -> Path:
    """A ground-truth folder: the generator's camera and (optionally) the subject's size."""
    _write(d / "camera.json", {"model": "PINHOLE", "width": 1280, "height": 720, "fx": 1480.0,
                               "fy": 1480.0, "cx": 640.0, "cy": 360.0})
    if subject:
        _write(d / "objects.json", {"1": {"name": subject, "mesh": f"meshes/{subject}.ply",
                                          "size_mm": TRUE_DIMS[subject]}})
    return d


def _record(out: Path, inputs: RecordInputs, **options: str) -> Path:
    return write_record(out, inputs, RecordOptions(**options))


# (subject, engine, variant) -> (Np, mean, sd); NA cases handled below
CLOUDS = {
    ("truck", "incremental", "masked"): (215_000, 2.36, 3.79),
    ("truck", "incremental", "masked_colmap"): (198_000, 2.10, 3.00),
    ("truck", "incremental", "raw"): (2_300_000, 24.94, 15.57),
    ("truck", "global", "masked"): (233_300, 0.62, 2.63),
    ("truck", "global", "masked_colmap"): (240_000, 0.70, 2.70),  # eval missing → NA
    ("truck", "global", "raw"): (279_200, 34.05, 23.35),
    ("car", "incremental", "masked"): (205_300, 2.21, 3.57),
    ("car", "incremental", "masked_colmap"): (190_000, 2.00, 3.10),
    ("car", "incremental", "raw"): (1_300_000, 17.59, 12.55),
    ("car", "global", "masked"): (246_500, 0.97, 2.01),
    ("car", "global", "masked_colmap"): (250_000, 1.01, 2.11),
    ("car", "global", "raw"): (0, 0, 0),  # reconstruction failed
}
N_REF = 133_100


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, list[Path], list[Path]]:
    root = tmp_path_factory.mktemp("tables")
    records: list[Path] = []
    for subject in ("truck", "car"):
        gt = _gt(root / subject / "gt", subject)
        for engine in ("incremental", "global"):
            base = root / subject / engine
            # controlled + reference (the reference record carries cleaning and dimensions)
            d = base / "controlled"
            status, cams, scl = _recon(d, engine, 455_800), _cameras(d), _scale(d, engine)
            records.append(_record(
                d / "record.json", RecordInputs(recon_status=status, cameras=cams, scale=scl,
                                                gt=_gt(base / "gt_camera_only")),
                video=f"{subject}_controlled", object="id1", subject=subject,
                scene_kind="controlled", variant="controlled", engine=engine))
            if (subject, engine) == ("car", "global"):
                dims: dict = {"status": "NA", "reason": "cloud too sparse for a box"}
            else:
                dims = dict(zip(("length", "width", "height"), MEASURED[(subject, engine)],
                                strict=True))
            clean = _write(base / "reference" / "clean.json", {
                "status": "ok", "n_input": 455_800, "n_after_plane": 300_000,
                "n_after_outliers": 200_000, "n_after_cluster": N_REF, "n_output": N_REF,
                "dimensions": dims,
                # reference --mesh: the reference itself against the true mesh
                "status_gt": "ok", "mean_gt": 0.31 if subject == "truck" else 0.42,
                "sd_gt": 0.2, "n_valid_gt": N_REF})
            records.append(_record(
                base / "reference" / "record.json",
                RecordInputs(recon_status=status, cameras=cams, scale=scl, clean=clean, gt=gt),
                video=f"{subject}_controlled", object="reference", subject=subject,
                scene_kind="controlled", variant="reference", engine=engine))
            for variant in ("masked", "masked_colmap", "raw"):
                d = base / variant
                n, mean, sd = CLOUDS[(subject, engine, variant)]
                failed = (subject, engine, variant) == ("car", "global", "raw")
                st = _recon(d, engine, n, status="NA" if failed else "ok",
                            reason="no image pair could be registered" if failed else None)
                if failed:
                    ev = _write(d / "eval.json", {"status": "NA", "reason": "no cloud",
                                                  "status_gt": "NA", "reason_gt": "no cloud"})
                else:
                    ev = _eval(d, mean, sd, n, N_REF, gt=(mean / 2, sd / 2))
                if (subject, engine, variant) == ("truck", "global", "masked_colmap"):
                    ev.unlink()  # the evaluate stage left nothing behind
                records.append(_record(
                    d / "record.json", RecordInputs(recon_status=st, scale=_scale(d, engine),
                                                    eval=ev),
                    video=f"{subject}_uncontrolled", object="id1", subject=subject,
                    scene_kind="uncontrolled", variant=variant, engine=engine))
        for engine in ("incremental", "global"):
            d = root / "multi" / subject / engine
            records.append(_record(
                d / "record.json", RecordInputs(recon_status=_recon(d, engine, 12_500),
                                                scale=_scale(d, engine),
                                                eval=_eval(d, 2.2, 3.78, 12_500, 1_125)),
                video="multi", object="id1" if subject == "truck" else "id2", subject=subject,
                scene_kind="multi", variant="masked", engine=engine))
    id_table = root / "profiles" / "table9.csv"
    id_table.parent.mkdir()
    id_table.write_text("object,ids_before,ids_after\ntruck,\"1, 12, 22\",\"1, 12, 22\"\n"
                        "car,\"2, 3\",2\n")
    tables, figures = root / "out" / "tables", root / "out" / "figures"
    written = build_tables(records, tables, figures, [id_table])
    return tables, figures, records, written


def _md_cell(md_path: Path, row_label: str, column: str) -> str:
    lines = [ln for ln in md_path.read_text().splitlines() if ln.startswith("|")]
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    for ln in lines[2:]:
        cells = [c.strip() for c in ln.strip("|").split("|")]
        if cells[0] == row_label:
            return cells[header.index(column)]
    raise AssertionError(f"no row {row_label!r} in {md_path}")


def test_reconstruction_csv_has_every_cloud_with_na_reasons(built) -> None:
    tables, _, records, _ = built
    df = pd.read_csv(tables / "reconstruction.csv")
    assert len(df) == len(records) == 2 * 2 * 5 + 4
    for col in ("video", "object", "subject", "variant", "engine", "n_points", "o2s", "mean",
                "sd", "mean_gt", "sd_gt", "scale_factor", "scale_error_mm", "scale_error_pct",
                "dense", "n_registered", "n_images", "status", "reason"):
        assert col in df.columns
    # "NA" means missing to pandas; read the status column as text
    df["status"] = pd.read_csv(tables / "reconstruction.csv", usecols=["status"], dtype=str,
                               keep_default_na=False)["status"]
    key = df.set_index(["subject", "engine", "variant", "scene_kind"])
    failed = key.loc[("car", "global", "raw", "uncontrolled")]
    assert failed["status"] == "NA"
    assert failed["reason"] == "reconstruct: no image pair could be registered"
    assert math.isnan(failed["mean"]) and math.isnan(failed["n_points"])
    assert failed["n_registered"] == 0 and failed["n_images"] == 40
    no_eval = key.loc[("truck", "global", "masked_colmap", "uncontrolled")]
    assert no_eval["status"] == "NA" and no_eval["reason"].startswith("evaluate_ref:")
    assert no_eval["n_points"] == 240_000 and math.isnan(no_eval["mean"])  # Np survives
    ok = key.loc[("truck", "incremental", "masked", "uncontrolled")]
    assert ok["status"] == "ok" and ok["mean"] == pytest.approx(2.36)
    assert ok["mean_gt"] == pytest.approx(1.18) and ok["scale_factor"] == 25.0
    assert ok["o2s"] == pytest.approx(N_REF / 215_000)
    # the consistency figures stand beside ok
    assert (ok["outside_fraction"], ok["sparse_outside_fraction"], ok["near_fraction"],
            ok["coverage_fraction"]) == (0.04, 0.03, 0.97, 0.88)
    assert math.isnan(failed["outside_fraction"]) and math.isnan(failed["near_fraction"])
    assert math.isnan(failed["sparse_outside_fraction"])
    # why a set was NA before mapping stays in its row
    assert (ok["stationary_fraction"], failed["stationary_fraction"]) == (0.02, 0.97)
    ref = key.loc[("truck", "incremental", "reference", "controlled")]
    assert ref["n_points"] == N_REF  # the reference cloud is the cleaned one
    # NA is written literally so a spreadsheet reader sees it
    assert "NA" in (tables / "reconstruction.csv").read_text()


def test_table5_places_masked_and_raw_values(built) -> None:
    tables, *_ = built
    t5 = tables / "table5_incremental.md"
    assert _md_cell(t5, "Truck", "Masked Np") == "215.0 K"
    assert _md_cell(t5, "Truck", "Masked Mean") == "2.36"
    assert _md_cell(t5, "Truck", "Masked SD") == "3.79"
    assert _md_cell(t5, "Truck", "Masked O2S") == f"{N_REF / 215_000:.2f}"
    assert _md_cell(t5, "Truck", "Masked (COLMAP mask) Mean") == "2.10"
    assert _md_cell(t5, "Truck", "Raw Np") == "2.30 M"
    assert _md_cell(t5, "Car", "Raw Mean") == "17.59"
    t6 = tables / "table6_global.md"
    assert _md_cell(t6, "Car", "Raw Np") == "NA"
    assert _md_cell(t6, "Car", "Raw Mean") == "NA"
    assert _md_cell(t6, "Truck", "Masked (COLMAP mask) Np") == "240.0 K"
    assert _md_cell(t6, "Truck", "Masked (COLMAP mask) Mean") == "NA"
    assert _md_cell(t6, "Truck", "Raw SD") == "23.35"
    # rows follow the paper's object order
    body = t5.read_text()
    assert body.index("| Truck") < body.index("| Car")


def test_table3_errors_and_table4_statistics(built) -> None:
    tables, *_ = built
    t3 = pd.read_csv(tables / "table3.csv")
    assert len(t3) == 2 * 3 * 2
    for r in t3.itertuples():
        if (r.subject, r.engine) == ("car", "global"):
            assert math.isnan(r.measured_mm) and math.isnan(r.error_mm)
            continue
        i = ("length", "width", "height").index(r.dimension)
        assert r.true_mm == TRUE_DIMS[r.subject][i]
        assert r.measured_mm == pytest.approx(MEASURED[(r.subject, r.engine)][i])
        assert r.error_mm == pytest.approx(abs(r.measured_mm - r.true_mm))
    t4 = pd.read_csv(tables / "table4.csv").set_index(["subjects", "engine"])
    for engine in ("incremental", "global"):
        errs = t3.loc[t3.engine == engine, "error_mm"].dropna().to_numpy()
        # truck and car only: the paper's set and every subject hold the same rows
        for subjects in ("paper", "all"):
            assert t4.loc[(subjects, engine), "n"] == len(errs)
            assert t4.loc[(subjects, engine), "mean_err_mm"] == pytest.approx(errs.mean())
            assert t4.loc[(subjects, engine), "sd_err_mm"] == pytest.approx(errs.std(ddof=0))
    assert _md_cell(tables / "table3.md", "Truck", "incremental Err") == "0.04"
    assert _md_cell(tables / "table3.md", "Truck", "MM") == "71.00"
    assert _md_cell(tables / "table3.md", "Car", "global") == "NA"


def test_reference_rows_against_the_true_mesh(built) -> None:
    """Each reference has its own row in the ground-truth table, from its cleaning report."""
    tables, _, records, _ = built
    gt = pd.read_csv(tables / "gt_accuracy.csv")
    ref = gt[gt["variant"] == "reference"].set_index(["subject", "engine"])
    assert len(ref) == 4 and ref.loc[("truck", "global"), "mean_gt"] == 0.31
    assert ref.loc[("car", "incremental"), "mean_gt"] == 0.42
    rec = json.loads(next(r for r in records if "reference" in r.parts).read_text())
    assert rec["stages"]["evaluate_gt"] == "ok" and "n_valid_gt" not in rec["clean_steps"]


def test_tables_2_8_9_10(built) -> None:
    tables, *_ = built
    assert _md_cell(tables / "table2.md", "Truck", "incremental Noisy") == "455.8 K"
    assert _md_cell(tables / "table2.md", "Car", "global Clean") == "133.1 K"
    t2 = pd.read_csv(tables / "table2.csv")
    assert (t2["n_after_plane"] == 300_000).all() and len(t2) == 4
    pairs = pd.read_csv(tables / "scale_pairs.csv")
    assert len(pairs) == 2 * len(built[2]) and set(pairs["used_for"]) == {"scale", "holdout"}
    t8 = pd.read_csv(tables / "table8.csv")
    assert len(t8) == 4 and set(t8.subject) == {"truck", "car"}
    assert (t8["mean"] == 2.2).all()
    assert (tables / "table9.csv").read_text().startswith("object,ids_before,ids_after")
    assert "1, 12, 22" in (tables / "table9.md").read_text()
    t10 = tables / "table10.md"
    assert _md_cell(t10, "incremental", "F [pix]") == "1500"
    assert _md_cell(t10, "incremental", "K1") == "-0.012"
    assert _md_cell(t10, "incremental", "K2") == "NA"  # SIMPLE_RADIAL has one radial term
    assert _md_cell(t10, "global", "F [pix]") == "1500"  # (fx + fy) / 2
    assert _md_cell(t10, "global", "P1") == "0.0003"
    assert _md_cell(t10, "true (generator)", "F [pix]") == "1480"


def test_figures_and_summary_written(built) -> None:
    tables, figures, _, written = built
    for name in ("figure11_cameras", "masked_vs_raw", "scale_errors", "dimension_errors"):
        png = figures / f"{name}.png"
        assert png in written
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = (tables / "summary.md").read_text()
    for title in ("Table 2", "Table 3", "Table 4", "Table 5 (incremental)", "Table 6 (global)",
                  "Table 8", "Table 9", "Table 10", "millimetres"):
        assert title in summary
    assert "../figures/figure11_cameras.png" in summary
    assert all(p.exists() for p in written)
    # nothing half-written left behind by the atomic writer
    assert not [p for p in tables.iterdir() if p.name.startswith(".")]


def test_camera_orbits_are_in_mm(built) -> None:
    tables, *_ = built
    orbits = pd.read_csv(tables / "camera_orbits.csv")
    ctrl = orbits[(orbits.subject == "truck") & (orbits.variant == "controlled")]
    for r in ctrl.itertuples():
        assert r.units == "mm"
        assert r.radius == pytest.approx(RADIUS_SFM * SCALE[r.engine], rel=1e-6)
        assert r.axis_ratio == pytest.approx(1.0, abs=1e-6)
        assert r.height_sd == pytest.approx(0.0, abs=1e-6)


def test_orbit_fit_recovers_tilted_circle_and_turn_direction() -> None:
    t = np.linspace(0, 1.5 * np.pi, 30)  # a partial arc
    pts = np.column_stack([3 * np.cos(t), np.full_like(t, 5.0), 3 * np.sin(t)]) + [10, 0, 0]
    fit = orbit_fit(pts)
    assert fit["radius"] == pytest.approx(3.0, rel=1e-6)
    assert fit["height_sd"] == pytest.approx(0.0, abs=1e-9)
    # cameras turn from +x towards +z about the y axis: right-hand normal is -y
    assert np.allclose(fit["normal"], [0, -1, 0], atol=1e-9)


def test_fmt_np_matches_paper_style() -> None:
    assert [fmt_np(v) for v in (812, 133_100, 2_300_000, None, float("nan"))] == [
        "812", "133.1 K", "2.30 M", "NA", "NA"]


def test_record_rejects_bad_variant_and_load_rejects_foreign_json(tmp_path: Path) -> None:
    status = _recon(tmp_path, "incremental", 10)
    with pytest.raises(ConfigError, match="variant"):
        _record(tmp_path / "r.json", RecordInputs(recon_status=status), video="v", object="id1",
                subject="truck", scene_kind="controlled", variant="cleaned", engine="incremental")
    with pytest.raises(InputError, match="not a subscene record"):
        load_record(status)


def test_missing_status_file_gives_na_record(tmp_path: Path) -> None:
    out = _record(tmp_path / "r.json", RecordInputs(recon_status=tmp_path / "nope" / "status.json",
                                                    scale=tmp_path / "nope" / "scale.json"),
                  video="v", object="id3", subject="car", scene_kind="uncontrolled",
                  variant="raw", engine="global")
    rec = load_record(out)
    assert rec["status"] == "NA" and rec["failed_stage"] == "reconstruct"
    assert "status.json was not written" in rec["reason"]
    assert len(rec["failures"]) == 2


def test_cloud_without_reference_keeps_its_own_figures(tmp_path: Path) -> None:
    """An own video with no controlled video of its subject: NA with the reason for the
    reference-based values, the point count, scale and cameras still filled."""
    d = tmp_path / "c"
    reason = "no reference: the sample sheet has no controlled video of subject 'box'"
    rec = load_record(_record(
        tmp_path / "r.json", RecordInputs(recon_status=_recon(d, "incremental", 5000),
                                          cameras=_cameras(d), scale=_scale(d, "incremental")),
        video="desk", object="id4", subject="box", scene_kind="other", variant="masked",
        engine="incremental", no_reference=reason))
    assert rec["status"] == "NA" and rec["failed_stage"] == "evaluate_ref"
    assert rec["reason"] == f"evaluate_ref: {reason}"
    m = rec["metrics"]
    assert m["n_points"] == 5000 and m["n_registered"] == 38 and m["scale_factor"] == 25.0
    assert m["mean"] is None and m["o2s"] is None
    # an eval.json without a mesh has the *_gt keys, all null: no ground-truth stage
    ev = _write(d / "eval.json", {"status": "ok", "mean": 1.0, "sd": 0.5, "n_points": 5000,
                                  "mesh": None, "status_gt": None, "reason_gt": None,
                                  "mean_gt": None})
    rec2 = load_record(_record(tmp_path / "r2.json", RecordInputs(
        recon_status=d / "status.json", scale=d / "scale.json", eval=ev), video="desk",
        object="id4", subject="box", scene_kind="other", variant="masked", engine="incremental"))
    assert rec2["status"] == "ok" and rec2["stages"]["evaluate_gt"] == "absent"
    tables = tmp_path / "t"
    build_tables([tmp_path / "r.json"], tables, tmp_path / "f")
    row = pd.read_csv(tables / "reconstruction.csv", keep_default_na=False).iloc[0]
    assert row["n_points"] == 5000 and row["mean"] == "NA" and row["reason"].endswith(reason)


def test_tables_without_records_write_na_tables(tmp_path: Path) -> None:
    """Only own videos without a subject or reference: the tables still exist."""
    assert _cli(["--out-tables", str(tmp_path / "t"), "--out-figures", str(tmp_path / "f")]) == 0
    assert (tmp_path / "t" / "summary.md").read_text().count("0 point clouds") == 1
    assert pd.read_csv(tmp_path / "t" / "reconstruction.csv").empty
    assert (tmp_path / "t" / "table5_incremental.md").exists()


def _cli(argv: list[str]) -> int:
    # the tables command alone: cli.main imports every stage module, some of them not ours
    parser = argparse.ArgumentParser(prog="subscene tables")
    configure_parser(parser)
    try:
        return run_cli(parser.parse_args(argv))
    except SubsceneError:
        return 2


def _record_cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="subscene record")
    record_stage.configure_parser(parser)
    try:
        return record_stage.run_cli(parser.parse_args(argv))
    except SubsceneError:
        return 2


def test_cli_record_reads_subject_from_objects_and_builds(tmp_path: Path) -> None:
    d = tmp_path / "c"
    status, cams, scl = _recon(d, "global", 5000), _cameras(d), _scale(d, "global")
    gt = _gt(tmp_path / "gt", "truck")
    objects = tmp_path / "objects.csv"
    objects.write_text("object,track_id,first,last,n_frames,status,reason,gt_id,subject\n"
                       "id1,1,1,40,40,ok,,1,truck\nid2,2,3,9,7,skipped,short,-1,\n")
    rec = tmp_path / "rec.json"
    assert _record_cli(["--out", str(rec), "--video", "v", "--object", "id1",
                        "--scene-kind", "controlled", "--variant", "controlled",
                        "--engine", "global", "--recon-status", str(status), "--cameras", str(cams),
                        "--scale", str(scl), "--objects", str(objects), "--gt", str(gt)]) == 0
    loaded = load_record(rec)
    assert loaded["subject"] == "truck"
    assert loaded["true_dimensions"] == {"length": 71.0, "width": 31.0, "height": 26.0}
    assert loaded["true_intrinsics"]["fx"] == 1480.0
    # an object the table does not have is the user's error, named
    assert _record_cli(["--out", str(rec), "--video", "v", "--object", "id9",
                        "--scene-kind", "controlled", "--variant", "controlled",
                        "--engine", "global", "--objects", str(objects)]) == 2
    out_t, out_f = tmp_path / "t", tmp_path / "f"
    assert _cli([str(rec), "--out-tables", str(out_t), "--out-figures", str(out_f)]) == 0
    assert (out_t / "summary.md").exists() and (out_f / "figure11_cameras.png").exists()
    # a table with no cloud of its kind still exists, with an NA-only body
    assert (out_t / "table5_global.md").exists()


def test_dimensions_from_the_cleaning_report_and_several_id_tables(tmp_path: Path) -> None:
    status = _recon(tmp_path / "c", "incremental", 1000)
    clean = _write(tmp_path / "clean.json", {"status": "ok", "n_input": 2000, "n_output": 1000,
                                             "dimensions": {"length": 70.0, "width": 30.0,
                                                            "height": 25.0, "up": [0, 0, 1]}})
    rec = _record(tmp_path / "r.json", RecordInputs(recon_status=status, clean=clean,
                                                    gt=_gt(tmp_path / "gt", "truck")),
                  video="truck_controlled", object="reference", subject="truck",
                  scene_kind="controlled", variant="reference", engine="incremental")
    assert load_record(rec)["dimensions"] == {"length": 70.0, "width": 30.0, "height": 25.0}
    ids = []
    for video in ("multi", "truck_uncontrolled"):
        p = tmp_path / video / "ids.csv"
        p.parent.mkdir()
        p.write_text("object,ids_before,ids_after\ntruck,\"1, 12\",1\n")
        ids.append(p)
    written = build_tables([rec], tmp_path / "t", tmp_path / "f", ids)
    assert {"table9_multi.csv", "table9_truck_uncontrolled.csv"} <= {p.name for p in written}
    t3 = pd.read_csv(tmp_path / "t" / "table3.csv")
    assert t3["error_mm"].tolist() == pytest.approx([1.0, 1.0, 1.0])


def test_table4_averages_the_papers_objects_and_every_subject() -> None:
    """The paper's Table 4 covers truck, car and airplane; a banana's curved box must not
    weigh in that row, only in the row over every subject."""
    true = {"truck": (71, 31, 26), "car": (73, 29, 31), "airplane": (93, 91, 27),
            "banana": (180, 35, 35)}
    recs = [{"subject": s, "engine": "incremental", "variant": "reference", "status": "ok",
             "true_dimensions": dict(zip(("length", "width", "height"), t, strict=True)),
             "dimensions": dict(zip(("length", "width", "height"),
                                    np.add(t, 9.0 if s == "banana" else 0.5), strict=True))}
            for s, t in true.items()]
    t4 = dimension_error_stats(dimension_errors(recs, ["incremental"]), ["incremental"])
    stats = t4.set_index("subjects")
    assert stats.loc["paper", "n"] == 9 and stats.loc["paper", "mean_err_mm"] == pytest.approx(0.5)
    assert stats.loc["all", "n"] == 12 and stats.loc["all", "mean_err_mm"] == pytest.approx(2.625)
    md = dimension_error_stats_section(t4, ["incremental"]).body
    assert "| Mean Err, all subjects | 2.625 |" in md


def test_masked_vs_raw_uses_a_log_axis_when_values_span_decades(tmp_path, monkeypatch) -> None:
    """A smeared raw cloud 200 mm off its reference beside 0.1 mm masked clouds: on a linear
    axis the masked bars vanish."""
    from subscene.report import figures

    saved = []
    monkeypatch.setattr(figures, "_save", lambda fig, path: saved.append(fig) or path)
    rows = [("truck", "incremental", "masked", 0.1), ("truck", "incremental", "raw", 200.0),
            ("car", "incremental", "masked", 0.12), ("car", "incremental", "raw", np.nan)]
    df = pd.DataFrame(rows, columns=["subject", "engine", "variant", "mean"]).assign(sd=0.05)
    for spread, scale in ((200.0, "log"), (1.0, "linear")):
        df.loc[1, "mean"] = spread
        figures._grouped_bars(df, "mean", "sd", ["incremental"], ["masked", "raw"], "mm", "t",
                              tmp_path / "f.png", log_if_spread=True)
        assert saved[-1].axes[0].get_yscale() == scale


def test_sd_bars_of_distances_stop_at_zero(tmp_path, monkeypatch) -> None:
    """A C2C distance is never negative: a spread cloud's mean - SD bar ends at 0."""
    from subscene.report import figures

    saved = []
    monkeypatch.setattr(figures, "_save", lambda fig, path: saved.append(fig) or path)
    df = pd.DataFrame([("broccoli", "incremental", "masked", 0.10, 0.33),
                       ("truck", "incremental", "masked", 0.08, 0.05)],
                      columns=["subject", "engine", "variant", "mean", "sd"])
    figures._grouped_bars(df, "mean", "sd", ["incremental"], ["masked"], "mm", "t",
                          tmp_path / "f.png")
    ax = saved[-1].axes[0]
    lows = np.concatenate([seg[:, :, 1].min(axis=1) for c in ax.collections
                           for seg in [np.asarray(c.get_segments())]])
    assert lows.min() == pytest.approx(0.0, abs=1e-12)
    assert sorted(lows) == pytest.approx([0.0, 0.03])
    assert ax.get_ylim()[0] >= 0.0
