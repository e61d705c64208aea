"""Post-processing of decoded geometry videos (paper, Sect. 4): the side information
(``side``), the decoder's steps (``steps``: stitching, smoothing, the stretch-adaptive
triangulation; ``post_cl`` runs the first two on OpenCL) and the encoder's smoothing
limits (``limits``)."""

from geovideo.codec.post.limits import SmoothingLimits
from geovideo.codec.post.side import ALWAYS, SideInfo, pack_side, side_info, unpack_side
from geovideo.codec.post.steps import (
    STEPS,
    PostProcessor,
    Processor,
    default_steps,
    frame_faces,
    parse_steps,
    processor,
)

__all__ = [
    "ALWAYS", "STEPS", "PostProcessor", "Processor", "SideInfo", "SmoothingLimits", "default_steps",
    "frame_faces", "pack_side", "parse_steps", "processor", "side_info", "unpack_side",
]  # fmt: skip
