"""atheris harness for the .gvs reader and the decode path behind it.

    pip install atheris && python tests/fuzz/fuzz_container.py [-max_total_time=60]

Every input is a would-be .gvs file: parsing must either succeed or raise FormatError, and
a parsed file's GOFs must decode to finite frames of the promised shape (and, with a source
block, to finite positions of the source mesh). Clips too large to
decode quickly are only parsed, so the fuzzer explores logic rather than allocation. Half
the inputs get their CRC recomputed, so that mutations reach the checks behind it; the
corpus (tests/fuzz/corpus-gvs, ignored by git) is seeded with small real streams
that reach every optional block (``seeds``).
"""

import os
import struct
import sys
import zlib

import atheris

with atheris.instrument_imports():
    import numpy as np

    from geovideo.codec import FormatError, container, encode, encode_clip, geometry_video, mesh, post
    from geovideo.codec.clip import ClipDecoder
    from geovideo.codec.mesh import synthetic
    from geovideo.codec.transform import NumpyTransform

CORPUS = os.path.join(os.path.dirname(__file__), "corpus-gvs")


def with_crc(data: bytes) -> bytes:
    if len(data) < container.HEADER.size:
        return data
    n = struct.unpack_from("<I", data, container.HEADER.size - 4)[0]
    if not container.HEADER.size + 4 <= n <= len(data):
        return data
    body = data[: n - 4]
    return body + struct.pack("<I", zlib.crc32(body)) + data[n:]


def one_input(data: bytes) -> None:
    if data and data[-1] & 1:
        data = with_crc(data)
    try:
        header, gofs = container.parse(data, len(data))
    except FormatError:
        return
    try:
        post.unpack_side(header.side, header.height)  # the side information, when there is any
    except FormatError:
        pass
    if 3 * header.gof_size * header.height * header.width > 1 << 16:
        return  # a valid but large clip: decoding it explores allocation, not logic
    dec = ClipDecoder(header, NumpyTransform())
    for k, g in enumerate(gofs[:4]):
        try:
            frames, _ = dec.decode_gof(k, data[g.offset : g.offset + g.length])
        except FormatError:
            continue
        assert frames.shape == (g.frames, header.height, header.width, 3)
        assert np.all(np.isfinite(frames))
        if header.connectivity and header.vertices <= 4096:
            try:
                positions, _, _ = dec.decode_source(k, data[g.offset : g.offset + g.length])
            except FormatError:
                continue
            assert positions.shape == (g.frames, header.vertices, 3) and np.all(np.isfinite(positions))


def seeds():
    """Small clips whose source blocks hold every optional part: the plain one (a closed mesh,
    its refinement), one far from 0 (the origin block), one with vt, a face wound against its
    neighbours and a face naming a vertex twice, and one of several parts (the chart tiles)."""
    v, faces = synthetic.creature(9, 1)
    yield "source", mesh.Sequence(v, faces), 8
    yield "origin", mesh.Sequence(v + 1e5, faces), 8
    odd = np.concatenate([faces[:1, [0, 2, 1]], faces[1:], [[faces[1, 0], faces[1, 0], faces[1, 1]]]])
    corners = np.arange(3 * len(odd)).reshape(-1, 3)
    texcoords = np.random.default_rng(0).random((corners.size, 2)).astype(np.float32)
    yield "imperfect", mesh.Sequence(v, odd, texcoords=texcoords, corner_texcoords=corners), 8
    yield "charts", mesh.Sequence(*synthetic.multi_part_creature(9, 1)), 16


if __name__ == "__main__":
    if not os.path.isdir(CORPUS):
        os.makedirs(CORPUS)
        seed = encode_clip(synthetic.wobbling_sphere(9, 8), gof_size=4, transform=NumpyTransform())
        with open(os.path.join(CORPUS, "seed.gvs"), "wb") as f:
            f.write(seed)
        for name, seq, size in seeds():
            gv = geometry_video.convert(seq, size, cut_rounds=1)
            seed = encode_clip(gv.frames, vertices=gv.vertices, gof_size=4, transform=NumpyTransform(),
                               source=encode.Source(gv.connectivity, gv.positions, 10), origin=gv.origin)  # fmt: skip
            with open(os.path.join(CORPUS, f"seed-{name}.gvs"), "wb") as f:
                f.write(seed)
    args = sys.argv + ([CORPUS] if not any(os.path.isdir(a) for a in sys.argv[1:]) else [])
    atheris.Setup(args, one_input)
    atheris.Fuzz()
