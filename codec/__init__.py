"""geovideo.codec: geometry videos to embedded bitstreams and back.

One folder per layer, each importing only those below it (pyproject.toml's import
contracts): ``mesh`` (sequences, files, formats) and ``transform`` (the 3D DWT) at the
bottom, then ``remesh`` (cut, parametrization, sampling, charts) and ``speck`` (3D-SPECK),
``post`` (the paper's post-processing) and ``source`` (the source mesh in the stream), the
``container`` (.gvs, FORMAT.md), the pipelines ``geometry_video`` (meshes to a geometry
video), ``clip`` (what a stream's GOFs share, and their decoder), ``encode`` (a geometry
video to a stream) and ``decode`` (a file to frames), and ``eval`` (metrics,
rate-distortion) on top. ``cl`` and ``errors`` serve them all.
"""

from geovideo.codec.clip import ClipDecoder
from geovideo.codec.container import ClipHeader, GofEntry, GvsFile
from geovideo.codec.encode import encode_clip
from geovideo.codec.errors import FormatError, MeshError

__all__ = ["ClipDecoder", "ClipHeader", "FormatError", "GofEntry", "GvsFile", "MeshError", "encode_clip"]
