"""Frames on demand: a clip too long to hold, read or computed a range of frames at a time.

A ``Frames`` has an array's ``shape``, ``dtype`` and ``len``; indexing it by a frame (an
int, a slice or an index array, then any further indices) returns an ndarray of those frames
only, and ``np.asarray`` the whole clip. ``chunks`` walks any array of frames, held or not, a
few frames at a time. ``FileFrames`` reads them from a file (a PC2 point cache, a clip file's frames).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from geovideo.codec.errors import MeshError


class Frames:
    """The frames of a clip, produced on demand by ``take``; see the module docstring."""

    shape: tuple[int, ...] = (0,)
    dtype: np.dtype = np.dtype(np.float64)

    def take(self, index: np.ndarray) -> np.ndarray:
        """The frames at ``index`` (int64, each in range), stacked."""
        raise NotImplementedError

    def __len__(self) -> int:
        return self.shape[0]

    @property
    def ndim(self) -> int:
        return len(self.shape)

    def __getitem__(self, key):
        rest: tuple = ()
        if isinstance(key, tuple):
            key, rest = key[0], key[1:]
        n = len(self)
        if isinstance(key, (int, np.integer)):
            t = int(key) + (n if key < 0 else 0)
            if not 0 <= t < n:
                raise IndexError(f"frame {int(key)} of {n}")
            return self.take(np.array([t], np.int64))[0][rest]
        if isinstance(key, slice):
            index = np.arange(*key.indices(n), dtype=np.int64)
        else:
            index = np.asarray(key)
            if index.dtype == bool:
                index = np.flatnonzero(index)
            if index.ndim != 1 or not np.issubdtype(index.dtype, np.integer):
                raise IndexError("frames are indexed by an int, a slice or a 1-D index array")
            index = np.where(index < 0, index + n, index).astype(np.int64)
            if len(index) and not (0 <= index.min() and index.max() < n):
                raise IndexError(f"frame index out of 0..{n - 1}")
        out = self.take(index)
        return out[(slice(None), *rest)] if rest else out

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        out = self.take(np.arange(len(self), dtype=np.int64))
        return out if dtype is None else out.astype(dtype, copy=False)


def runs(index: np.ndarray) -> list[tuple[int, int, int]]:
    """``index`` as runs of consecutive frames: ``(position in index, first frame, count)``."""
    if len(index) == 0:
        return []
    breaks = np.flatnonzero(np.diff(index) != 1) + 1
    starts = np.concatenate([[0], breaks])
    ends = np.concatenate([breaks, [len(index)]])
    return [(int(a), int(index[a]), int(b - a)) for a, b in zip(starts, ends)]


def chunks(frames, size: int = 16) -> Iterator[tuple[int, np.ndarray]]:
    """``(first frame, frames[first : first + size])`` over an array of frames, held or not."""
    for a in range(0, len(frames), size):
        yield a, np.asarray(frames[a : a + size])


def columns(vertices, which: np.ndarray):
    """``vertices[:, which]`` of ``vertices (T, V, 3)``, still on demand where it was."""
    if isinstance(vertices, Shifted):
        return Shifted(columns(vertices.base, which), vertices.offset)
    if isinstance(vertices, FileFrames) and len(vertices.shape) == 3:
        picked = np.asarray(which) if vertices.columns is None else vertices.columns[which]
        return FileFrames(vertices.path, vertices.offset, vertices.stored, vertices.dtype, picked)
    return vertices[:, which]


class Shifted(Frames):
    """Frames ``base - offset`` in float64, made as they are asked for: a clip moved to its
    origin (``geometry_video.convert``) without holding it."""

    def __init__(self, base, offset: np.ndarray):
        self.base, self.offset = base, np.asarray(offset, np.float64)
        self.shape, self.dtype = tuple(base.shape), np.dtype(np.float64)

    def take(self, index: np.ndarray) -> np.ndarray:
        return np.asarray(self.base[index], np.float64) - self.offset


class FileFrames(Frames):
    """Frames of ``stored`` shape ``(T, ...)``, little-endian float32 from byte ``offset`` of
    a file (a PC2 point cache, an uncompressed array of a clip file), read a range of frames
    at a time as ``dtype`` (plain reads, not a memory map, whose pages would stay in the
    process's resident set); ``columns`` picks vertices of ``(T, V, 3)`` frames."""

    def __init__(self, path: str | Path, offset: int, stored: tuple[int, ...], dtype=np.float64, columns=None):
        self.path, self.offset, self.stored, self.columns = Path(path), offset, tuple(stored), columns
        self.dtype = np.dtype(dtype)
        self.shape = self.stored if columns is None else (self.stored[0], len(columns), *self.stored[2:])

    def take(self, index: np.ndarray) -> np.ndarray:
        out = np.empty((len(index), *self.shape[1:]), self.dtype)
        per_frame = int(np.prod(self.stored[1:]))
        try:
            with open(self.path, "rb") as f:
                for at, first, count in runs(index):
                    f.seek(self.offset + first * per_frame * 4)
                    block = np.fromfile(f, "<f4", count * per_frame)
                    if block.size != count * per_frame:
                        raise MeshError(
                            f"{self.path}: cut short, frame {first + block.size // per_frame + 1} is missing"
                        )
                    block = block.reshape(count, *self.stored[1:])
                    out[at : at + count] = block if self.columns is None else block[:, self.columns]
        except OSError as e:
            raise MeshError(f"{self.path}: cannot read: {e.strerror or e}") from None
        return out
