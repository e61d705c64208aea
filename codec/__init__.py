"""geovideo.codec: geometry videos to embedded bitstreams and back.

Stages, one module each: ``mesh`` (sequences in and out, validation; ``formats`` glTF and
USD), ``cut`` (one cut for all frames), ``parametrize`` (stretch-minimizing map onto the
square), ``sampling`` (the N x N grid), ``charts`` (several parts on one grid),
``geometry_video`` (these together, and the clip file), ``dwt`` (3D wavelet
transform, numpy reference) and ``dwt_cl`` (the same on OpenCL), ``speck`` (3D-SPECK, C
core) and ``speck_reference`` (its pure-Python twin), ``container`` (the .gvs file, see
FORMAT.md), ``clip`` (the pipeline over a whole geometry video), the post-processing of
Sect. 4 (``post``: side information and the decoder's steps; ``stitch`` the boundary map and
stitching, ``smooth`` feature blocks and directional Taubin smoothing, ``post_cl`` both on
OpenCL, ``triangulate`` the stretch-adaptive triangulation, C core; ``bits`` their bit
codes), ``metrics`` (RMS surface distance, bpv), ``evaluate`` (rate-distortion) and
``synthetic`` (built-in test data); the source mesh in the stream (``source_mesh``: the
connectivity block, sampling at the source vertices; ``refine``: the refinement layer that
carries a GOF past the geometry video's floor).
"""

from .clip import ClipDecoder, encode_clip
from .container import ClipHeader, GofEntry, GvsFile
from .errors import FormatError, MeshError

__all__ = ["ClipDecoder", "ClipHeader", "FormatError", "GofEntry", "GvsFile", "MeshError", "encode_clip"]
