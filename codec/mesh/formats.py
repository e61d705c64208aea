"""What the readers of the formats users hold their animations in share (``gltf``, ``usd``,
``ply``): limits on what an untrusted file may make us allocate, the message naming a missing
optional extra, and polygons split into fans."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from geovideo.codec.errors import MeshError

GLTF_SUFFIXES = (".glb", ".gltf")
USD_SUFFIXES = (".usd", ".usda", ".usdc")
MAX_FRAMES = 1 << 20
MAX_POSITIONS = 1 << 30  # frames x vertices of a clip (24 GiB as float64)
# A source mesh's size, the same on the way in (mesh.validate) and in a file's connectivity
# block, whose streams a decoder inflates to sizes these bound (a few GiB at most).
MAX_VERTICES = 1 << 24
MAX_FACES = 1 << 25
MAX_COORDINATE = 1e15
"""The largest coordinate a clip may have: its coefficients and steps then stay well within
the stream's limits and float32's range."""


def need(module: str, extra: str):
    """``module``, imported, or a ``MeshError`` naming the extra that installs it."""
    try:
        return __import__(module)
    except ImportError:
        raise MeshError(f"reading this file needs {module}: pip install 'geovideo[{extra}]'") from None


def check_size(path: Path, frames: int, vertices: int) -> None:
    """``MeshError`` when a clip of ``frames`` x ``vertices`` positions is more than a reader holds."""
    if frames * vertices > MAX_POSITIONS:
        raise MeshError(f"{path}: {frames} frames of {vertices} vertices are more positions than this reader holds "
                        f"({MAX_POSITIONS})")  # fmt: skip


def fan_corners(counts: np.ndarray) -> np.ndarray:
    """``(T, 3) int64``: the triangles of polygons of ``counts`` corners each (all at least 3)
    as fans from each one's first corner, by their positions in the polygons' flat corner list."""
    counts = np.asarray(counts, np.int64)
    start = np.cumsum(counts) - counts
    per = counts - 2  # triangles per polygon
    poly = np.repeat(np.arange(len(counts)), per)
    j = np.arange(int(per.sum())) - np.repeat(np.cumsum(per) - per, per) + 1
    return np.stack([start[poly], start[poly] + j, start[poly] + j + 1], axis=1)
