"""The reconstruct stage's options: :class:`ReconstructOptions` (its --help and config) and the
CPU stereo settings it nests, :class:`DensifyOptions` (the --dense-* options)."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from subscene.core.errors import ConfigError
from subscene.core.options import opt, validate
from subscene.core.vocab import ENGINES
from subscene.reconstruction.outline import CutoutOptions
from subscene.reconstruction.sfm.settings import parse_colmap_option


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
    threads: int = opt(0, min=0, cli=False)
    """OpenCV and KD-tree threads (0: all cores); reconstruct passes its own --threads"""

    def __post_init__(self) -> None:
        validate(self, "densify")
        if self.block_size % 2 == 0:
            raise ConfigError(f"densify block_size (--dense-block-size): {self.block_size} is "
                              "even; SGBM needs an odd window")

    def cutout(self) -> CutoutOptions:
        """How stereo, the outline check and the keypoints at the cut read a cut-out view."""
        return CutoutOptions(black_threshold=self.black_threshold,
                             mask_erode_px=self.mask_erode_px,
                             occluder_margin_px=self.occluder_margin_px,
                             carve_margin_px=self.carve_margin_px,
                             max_image_size=self.max_image_size, threads=self.threads)


MATCHERS = ("auto", "exhaustive", "sequential")
DENSE_MODES = ("auto", "cuda", "cpu", "none")
CAMERA_MODELS = ("SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV")


@dataclass(frozen=True)
class ReconstructOptions:
    """How to reconstruct one subscene."""

    engine: str = opt("incremental", choices=ENGINES)
    """mapping engine: incremental (COLMAP) or global (GLOMAP)"""
    matcher: str = opt("auto", choices=MATCHERS)
    """exhaustive, sequential (video order, by file name), or auto: exhaustive up to
    --exhaustive-max-images images, sequential beyond"""
    exhaustive_max_images: int = opt(100, min=2)
    """with matcher auto, the largest set matched exhaustively (a 360° turntable video needs
    its last frames matched to its first, which sequential matching without a vocabulary tree
    does not do; 60 samples plus the frames `subscene mask --adaptive` adds stay under it)"""
    sequential_overlap: int = opt(10, min=1, flag="--overlap")
    """sequential matching: each image is matched to this many following images, plus images
    at quadratic offsets (1, 2, 4, 8, ...)"""
    filter_stationary: bool = False
    """drop matches that do not move between two images (COLMAP's filter_stationary_matches;
    off by default, like the SfM defaults the paper used): with a fixed camera (turntable),
    background left inside the object's box stays put while the object turns, and those
    matches tie the object's motion to the background"""
    max_stationary: float = opt(0.5, min=0.0, max=1.0)
    """a frame set whose verified matches mostly stand still (more than this share move at most
    COLMAP's stationary_matches_max_error, 4 px) is NA before mapping, and with exhaustive
    matching as soon as 40 sampled pairs show it: a fixed camera saw a static background and a
    moving object, two motions no SfM engine can map as one (the demo's raw frames:
    89-99.6 %, its cut-out and controlled views: 1-14 %); 1: map anyway"""
    camera_model: str = opt("SIMPLE_RADIAL", choices=CAMERA_MODELS)
    """COLMAP camera model, one camera shared by all images; focal length and distortion are
    estimated (unknown intrinsics, as in the paper)"""
    intrinsics: Path | None = None
    """camera.json ({"model", "width", "height", "fx", "fy", "cx", "cy"}, optional
    "pixel_convention": "opencv" (default, as `subscene synth` writes) or "colmap") with known
    intrinsics, kept fixed in bundle adjustment; rescaled when the images are a resized copy"""
    occluders: Path | None = None
    """occluders.png of `subscene mask` (static pixels inside the object's box): CPU stereo
    leaves their edge out (--dense-occluder-margin-px), and its outline check does not count
    a view where one of them hides the object"""
    max_features: int | None = opt(None, min=1)
    """SIFT features per image; none: 8192, or 16384 with masks (COLMAP caps features before
    it applies the mask)"""
    cut_margin: float = opt(2.0, min=0.0)
    """keypoints closer than this many of their own SIFT scales to black pixels (at or below
    --dense-black-threshold) describe the cut in a cut-out view (the outline, a static
    occluder's edge), not the object (see keypoints.py): incremental mapping takes their
    observations out of the model after mapping and adjusts it again, global mapping leaves
    their verified matches out of its view graph; 0: keep them (the workflow's frames that are
    not cut out: raw, controlled, and masked_colmap, whose mask leaves the image whole)"""
    max_image_size: int | None = opt(None, min=16)
    """downscale images for feature extraction to this longest side (keypoints stay in
    full-resolution pixels); none: full size"""
    dense: str = opt("auto", choices=DENSE_MODES)
    """cuda (COLMAP patch-match MVS), cpu (rectified stereo pairs,
    subscene.reconstruction.stereo), none, or auto (cuda when pycolmap has it, else cpu)"""
    min_registered: int | None = opt(None, min=1)
    """fewest registered images for status ok; none: max(5, half the images)"""
    max_map_seconds: int | None = opt(None, min=1)
    """stop incremental mapping after this long and keep what it has (a struggling mapper on
    a bad subscene can take many minutes); none: no limit"""
    threads: int = opt(0, min=0)
    """CPU threads for feature extraction, matching, global mapping and CPU stereo (incremental
    mapping runs on one, where it is repeatable); 0: all cores (give the workflow rule's
    threads so that parallel jobs do not oversubscribe the machine)"""
    seed: int = opt(0, min=0)
    """random seed of RANSAC and mapping (a mapping retry uses seed + attempt)"""
    map_attempts: int = opt(3, min=1)
    """mapping tries (other seeds) while the largest model registers < 90% of the images or
    puts over a quarter of its points outside the object's outline (cut-out views); a try
    that registers no more images than the best one so far, or under a quarter of them
    (nothing to join: the views do not connect), stops the tries"""
    database: Path | None = None
    """matched feature database shared by the runs on one frame set (e.g. both engines):
    reused when it was made from the same images, masks and extraction/matching settings,
    else built and written there; none: a private one"""
    features: Path | None = None
    """unmatched SIFT database shared by the runs on the same frames with and without COLMAP
    masks (raw, masked_colmap): extracted once without masks, and a run with masks keeps the
    keypoints inside them, which is what COLMAP's own masking does (it detects on the whole
    image, then drops the keypoints under the mask); reused when made from the same images
    and extraction settings, else built and written there; none: extract in every run"""
    colmap: tuple[str, ...] = opt((), cli=False)
    """pycolmap settings as SECTION.KEY=VALUE (sections: see COLMAP_SECTIONS), applied over
    the ones this stage chooses; the command line gives them as repeated --colmap-option"""
    densify: DensifyOptions = opt(factory=DensifyOptions, cli=False)
    """CPU stereo settings (--dense-* options)"""

    def dense_options(self) -> DensifyOptions:
        """The CPU stereo settings, on this stage's threads."""
        return replace(self.densify, threads=self.threads)

    def cutout(self) -> CutoutOptions:
        """How the keypoints at the cut, the mapping judge and CPU stereo read a cut-out view."""
        return self.dense_options().cutout()

    def __post_init__(self) -> None:
        validate(self, "reconstruct")
        object.__setattr__(self, "colmap", tuple(self.colmap))
        for item in self.colmap:
            parse_colmap_option(item)
