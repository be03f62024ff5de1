"""The reconstruct stage's options: :class:`ReconstructOptions` (its --help and config) and the
CPU stereo settings it nests, :class:`DensifyOptions` (the --dense-* options)."""

from __future__ import annotations

from dataclasses import dataclass

from subscene.core.errors import ConfigError
from subscene.core.options import opt, validate
from subscene.reconstruction.outline import CutoutOptions


@dataclass(frozen=True)
class DensifyOptions:
    """CPU stereo densification settings."""

    max_image_size: int = opt(640, min=16, flag="--max-size")
    """longest side of the object for stereo matching: the box its sparse points span in the
    view where it is largest (downscaled beyond, for speed; a small object in a large frame,
    like each toy of the multi demo, is matched at full resolution)"""
    min_angle_deg: float = opt(4.0, min=0.0)
    """smallest angle between the two views of a pair, seen from the scene centre"""
    max_angle_deg: float = opt(25.0, gt=0.0)
    """largest angle between the two views of a pair"""
    target_angle_deg: float = opt(10.0, gt=0.0)
    """preferred pair angle: wider is more precise, narrower matches more pixels"""
    block_size: int = opt(5, min=1)
    """SGBM window size (odd)"""
    max_lr_diff: float = opt(1.0, min=0.0)
    """left-right consistency: largest disagreement in pixels"""
    black_threshold: int = opt(10, min=0, max=255)
    """pixels whose channels are all at or below this are masked background (ignored)"""
    mask_erode_px: int = opt(2, min=0)
    """shrink the valid region so windows at the object's outline do not straddle the black"""
    occluder_margin_px: int = opt(6, min=0)
    """with occluders (the mask stage's occluders.png), also leave out of stereo the pixels
    this close to a static occluder: a cut at a pillar stands still while the object turns
    behind it, and windows that straddle it match the cut, not the object"""
    min_consistent: int = opt(2, min=1)
    """depth maps (the pair's own included) that must agree on a point to keep it"""
    depth_tolerance: float = opt(0.01, gt=0.0)
    """relative depth agreement for the multi-view check"""
    check_pairs: int = opt(8, min=0)
    """other pairs (nearest by viewing direction) a point is checked against"""
    voxel_fraction: float = opt(0.0015, gt=0.0)
    """voxel size as a fraction of the scene's extent (sparse points, 2-98 percentiles)"""
    outlier_k: int = opt(16, min=1)
    """statistical outlier filter: neighbours of each fused point"""
    outlier_std: float = opt(2.0, gt=0.0)
    """statistical outlier filter: keep mean neighbour distances within mean + this x SD"""
    max_pairs: int = opt(200, min=1)
    """most stereo pairs matched"""
    dark_point_max: int = opt(20, min=0, max=255)
    """drop points whose colour's brightest channel is at or below this: black is background
    here, and stereo on a matt-black turntable (rendered at 9 +- 2, half of it above
    black_threshold) gives a slab of noise that was 16 % of the demo airplane's masked
    cloud; 0: keep every colour"""
    carve_views: int = opt(1, min=0)
    """drop a point that lands on masked-out pixels (black, or outside the COLMAP mask) of at
    least this many views: stereo fattens an object beyond its outline, and every other view
    of that spot sees the background; 0: keep every point"""
    carve_margin_px: int = opt(1, min=0)
    """outline tolerance of the carving (pixels at stereo resolution): one pixel for pose
    error; stereo's flaps past an edge reach about two (demo car at 2: 74.4 x 30.4 mm for
    73 x 29, at 1: 74.3 x 30.3, at 0: 74.1 x 30.0 but 12 % of the points gone)"""
    threads: int = opt(-1, min=-1, cli=False)
    """OpenCV and KD-tree threads (-1: all cores); reconstruct passes its own --threads"""

    def __post_init__(self) -> None:
        validate(self, "densify")
        if self.block_size % 2 == 0:
            raise ConfigError(f"densify block_size (--dense-block-size): {self.block_size} is "
                              "even; SGBM needs an odd window")

    def cutout(self) -> CutoutOptions:
        """How stereo, the outline check and the keypoints at the cut read a cut-out view."""
        return CutoutOptions(self.black_threshold, self.mask_erode_px, self.occluder_margin_px,
                             self.carve_margin_px, self.max_image_size, self.threads)
