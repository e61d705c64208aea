"""geovideo.codec: geometry videos to embedded bitstreams and back.

Stages, one module each: ``dwt`` (3D wavelet transform, numpy reference) and ``dwt_cl``
(the same on OpenCL), ``speck`` (3D-SPECK, C core) and ``speck_reference`` (its pure-Python
twin), ``container`` (the .gvs file, see FORMAT.md), ``clip`` (the pipeline over a whole
geometry video) and ``synthetic`` (built-in test clips).
"""

from .clip import ClipDecoder, encode_clip
from .container import ClipHeader, GofEntry, GvsFile
from .errors import FormatError

__all__ = ["ClipDecoder", "ClipHeader", "FormatError", "GofEntry", "GvsFile", "encode_clip"]
