"""Animated meshes: the sequence and its checks (``sequence``), frames read on demand
(``frames``), files in and out (``files``; PLY in ``ply``, glTF in ``gltf``, USD in ``usd``,
their limits in ``formats``), built-in test animations (``synthetic``)."""

from geovideo.codec.mesh.files import (
    load,
    mesh_files,
    open_pc2,
    read_obj,
    read_pc2,
    read_textured_obj,
    write_obj,
    write_pc2,
    write_ply,
)
from geovideo.codec.mesh.frames import FileFrames, Frames, Shifted, chunks, columns
from geovideo.codec.mesh.ply import read_ply
from geovideo.codec.mesh.sequence import (
    Sequence,
    Topology,
    coincident,
    collapsed,
    degenerate_faces,
    face_areas,
    half_edges,
    loose_places,
    normal_curvature,
    orient,
    split_fans,
    split_quads,
    topology,
    twins,
    validate,
)

__all__ = [
    "FileFrames", "Frames", "Sequence", "Shifted", "Topology", "chunks", "coincident", "collapsed", "columns",
    "degenerate_faces", "face_areas", "half_edges", "load", "loose_places", "mesh_files", "normal_curvature",
    "open_pc2", "orient", "read_obj", "read_pc2", "read_ply", "read_textured_obj", "split_fans", "split_quads",
    "topology", "twins", "validate", "write_obj", "write_pc2", "write_ply",
]  # fmt: skip
