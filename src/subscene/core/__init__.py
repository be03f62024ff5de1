"""Shared building blocks: errors, atomic writes, file formats (JSON, PLY, MOT, video, COLMAP), box geometry and ground-truth matching."""
