"""status.json of the reconstruct stage, and the result :func:`reconstruct` returns.

SfM fills its part of the status itself (:func:`~subscene.reconstruction.sfm.run.run_sfm`):
one record, its keys in the order docs/contracts.md lists them.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from subscene.core.jsonio import json_safe, write_json

if TYPE_CHECKING:
    from subscene.reconstruction.options import ReconstructOptions

UNITS_SFM = "sfm"
"""the units label of a cloud before scaling (SfM units, arbitrary scale); "mm" after"""


@dataclass
class ReconStatus:
    """status.json, written once when the stage ends (every key in docs/contracts.md)."""

    status: str
    """ok, or NA with the reason"""
    reason: str
    engine: str
    matcher: str
    """the matcher used (auto resolved to exhaustive or sequential)"""
    n_images: int
    min_registered: int
    camera_model: str
    intrinsics_fixed: bool
    masks: bool
    threads: int
    options: dict[str, Any]
    """every ReconstructOptions field, as given"""
    database: str | None = None
    """the shared matched database (--database), or null: a private one"""
    features: str | None = None
    """built (extracted and matched here) or reused (from --database); null: SfM did not run"""
    extraction: str | None = None
    """how this run's SIFT features came: own (extracted here), built / reused (the shared
    unmasked features of --features, masked here); null: none extracted here (the matched
    database was reused, or SfM did not run)"""
    n_registered: int = 0
    n_models: int | None = None
    map_attempts: int | None = None
    stationary_fraction: float | None = None
    """share of the verified matches that stand still between their two images (<= 4 px);
    above --max-stationary the set is NA before mapping, told from 40 sampled pairs before
    the rest are matched (exhaustive matching); null: SfM did not run"""
    sparse_outside_fraction: float | None = None
    """share of the model's sparse points that land on background in some view (a correct
    model keeps it near zero), after views_dropped left; null where the views are not cut
    out (raw frames)"""
    sparse_outside_often_fraction: float | None = None
    """the same in at least 5 views (a quarter of the views of a model of fewer than 20, at
    least 2); above 0.15 beside a sparse_outside_fraction above 0.25 the log calls the
    cameras probably wrong; null where the views are not cut out"""
    views_dropped: list[str] = field(default_factory=list)
    """registered views taken out of the model because their pose contradicts their own
    outline (more of the sparse points on background there than 5 % and 4x the median view)"""
    cut_observations: dict[str, int] | None = None
    """{"observations", "points"} taken out of the model's tracks because their keypoints
    lie at the cut (--cut-margin) before it was adjusted again; null: not looked for"""
    cut_matches: dict[str, int] | None = None
    """global mapping: {"matches", "pairs"} of verified matches at the cut left out of the
    view graph before mapping, and the pairs left under the minimum of inliers; null:
    incremental mapping, or not looked for"""
    n_cameras: int | None = None
    n_points_sparse: int = 0
    n_points: int = 0
    """points in cloud.ply"""
    dense: str = "none"
    """cuda-mvs, cpu-stereo or none (cloud.ply is the sparse cloud)"""
    dense_stereo: dict[str, float | None] | None = None
    """CPU stereo: pairs, vertical_pairs, raw_points, consistent_points, outside_outline,
    outside_fraction"""
    dense_error: str | None = None
    intrinsics: dict[str, Any] = field(default_factory=dict)
    mean_reprojection_error: float | None = None
    mean_track_length: float | None = None
    units: str = UNITS_SFM
    seconds: dict[str, float] = field(default_factory=dict)
    """extract, probe, match, copy_database, map, export, densify, total (the steps that ran)"""

    def write(self, path: Path) -> Path:
        return write_json(path, asdict(self))


@dataclass
class ReconResult:
    recon_dir: Path
    status: str
    reason: str
    n_images: int
    n_registered: int
    n_points: int
    dense: str

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def cloud(self) -> Path:
        return self.recon_dir / "cloud.ply"

    @property
    def sparse_ply(self) -> Path:
        return self.recon_dir / "sparse.ply"

    @property
    def sparse(self) -> Path:
        return self.recon_dir / "sparse"

    @property
    def cameras_csv(self) -> Path:
        return self.recon_dir / "cameras.csv"

    @property
    def status_json(self) -> Path:
        return self.recon_dir / "status.json"


def options_json(opts: ReconstructOptions) -> dict:
    return json_safe({k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(opts).items()})
