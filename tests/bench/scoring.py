"""How rd.py and charts.py score every method alike: the same reference structures of the
evaluated frames (``Scorer``), and one row per rate (``point``)."""

from __future__ import annotations

import numpy as np

from geovideo.codec import mesh
from geovideo.codec.eval import metrics


class Scorer:
    """The reference structures of the evaluated frames, shared by every method."""

    def __init__(self, seq: mesh.Sequence, which, samples: int):
        self.which = list(which)
        self.refs = {t: metrics.OriginalFrame(seq.vertices[t], seq.faces, samples) for t in self.which}

    def mesh(self, meshes) -> tuple[float, float]:
        """Mean RMS and mean diagonal over the frames; ``meshes[t]``: (vertices, faces)."""
        errs = [self.refs[t].compare(np.asarray(meshes[t][0], np.float64), meshes[t][1]) for t in self.which]
        return float(np.mean([e.rms for e in errs])), float(np.mean([e.diagonal for e in errs]))

    def grid(self, images, origin=(0.0, 0.0, 0.0)) -> tuple[float, float]:
        """The same for geometry images: ``images[t]``: (N, N, 3), their coordinates from ``origin``."""
        errs = [self.refs[t].compare_grid(np.asarray(images[t], np.float64) + origin) for t in self.which]
        return float(np.mean([e.rms for e in errs])), float(np.mean([e.diagonal for e in errs]))


def point(method, param, nbytes, vertices, frames, rms_diag, enc_s, dec_s) -> dict:
    rms, diag = rms_diag
    return {"method": method, "param": param, "bytes": int(nbytes), "bpv": 8.0 * nbytes / (vertices * frames),
            "rms": rms, "rms_diag_pct": 100 * rms / diag, "encode_s": enc_s, "decode_s": dec_s}  # fmt: skip
