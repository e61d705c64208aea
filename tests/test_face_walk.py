"""The connectivity block's faces stream in C (c/face_walk.c) against its Python reference
(``face_walk._walk``): the same bytes from the same faces, and from any bytes the same faces or
the same error."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from geovideo.codec import FormatError, mesh
from geovideo.codec.mesh import synthetic
from geovideo.codec.source import _face_walk, connectivity, face_walk


def _mesh(kind: str):
    """(q, canonical faces, sign) of a small mesh: a sphere-like creature at random places (the
    walk must not care), a grid whose places are coarse enough to tie, or a few loose parts with
    a non-manifold edge, a duplicated face and a face turned the other way."""
    if kind == "fan":  # a vertex of 150 faces: more neighbours than the front scan looks at
        n = 150
        ang = 2 * np.pi * np.arange(n) / n
        rim = np.stack([512 + 400 * np.cos(ang), 512 + 400 * np.sin(ang)], 1)
        q = np.rint(np.concatenate([[[512, 512]], rim, 0.5 * rim + 256])).astype(np.int64)
        i = np.arange(n)
        inner = np.stack([np.zeros(n, int), 1 + i, 1 + (i + 1) % n], 1)  # the fan around vertex 0
        outer = np.stack([1 + i, 1 + n + i, 1 + (i + 1) % n], 1)  # faces on its rim's other side
        faces = np.concatenate([inner, outer])
        faces, _ = connectivity.canonical(faces)
        return q, faces, connectivity.orientation(q, faces)
    if kind == "creature":
        v, f = synthetic.creature(2, 2)
        seq = mesh.Sequence(v, f)
        rng = np.random.default_rng(3)
        q = rng.integers(0, 1 << 10, (seq.vertices.shape[1], 2))
        faces = seq.faces
    else:
        n = 9
        idx = np.arange(n * n).reshape(n, n)
        a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
        faces = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])
        yy, xx = np.divmod(np.arange(n * n), n)
        q = np.stack([xx // 2, yy // 2], 1)  # four vertices to a place: ties and escapes
        if kind == "stacked":  # every vertex at one place: the search must stay bounded all the same
            q = np.full((n * n, 2), 7)
        if kind == "odd":
            q = np.stack([xx * 3, yy * 3], 1)
            extra = [[0, 1, 80], [0, 1, 79], faces[5], faces[7][::-1], [40, 70, 75]]  # fan, twin, flipped, far
            faces = np.concatenate([faces[: len(faces) // 3], np.array(extra)])
    faces, _ = connectivity.canonical(faces)
    return q.astype(np.int64), faces, connectivity.orientation(q, faces)


@pytest.mark.parametrize("kind", ["creature", "ties", "odd", "fan", "stacked"])
def test_the_c_walk_encodes_and_decodes_as_the_reference(kind):
    q, faces, sign = _mesh(kind)
    code = face_walk._walk(q, sign, len(faces), faces=faces)
    assert _face_walk.encode(q, sign, faces) == code
    assert np.array_equal(face_walk.decode(code, q, len(faces), sign), faces)
    assert np.array_equal(face_walk.decode_reference(code, q, len(faces), sign), faces)


def test_the_walk_codes_a_regular_mesh_in_few_bits():
    """On a regular grid nearly every corner is rank 0: under a bit a face once the models have
    learnt."""
    n = 48
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    faces, _ = connectivity.canonical(np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)]))
    yy, xx = np.divmod(np.arange(n * n), n)
    q = np.stack([4 * xx, 4 * yy], 1)
    code = face_walk.encode(faces, q, connectivity.orientation(q, faces))
    assert 8 * len(code) < 1.0 * len(faces)


@settings(max_examples=80, deadline=None)
@given(data=st.data())
def test_any_bytes_give_the_references_faces_or_its_error(data):
    q, faces, sign = _mesh(data.draw(st.sampled_from(["creature", "ties", "odd", "fan"])))
    code = bytearray(face_walk._walk(q, sign, len(faces), faces=faces))
    for _ in range(data.draw(st.integers(1, 6))):
        code[data.draw(st.integers(0, len(code) - 1))] = data.draw(st.integers(0, 255))
    if data.draw(st.booleans()):
        code = code[: data.draw(st.integers(0, len(code)))]
    try:
        want = face_walk.decode_reference(bytes(code), q, len(faces), sign)
    except FormatError as e:
        want = str(e)
    try:
        got = face_walk.decode(bytes(code), q, len(faces), sign)
    except FormatError as e:
        got = str(e)
    if isinstance(want, str):
        assert got == want
    else:
        assert np.array_equal(got, want)


def test_the_c_walk_refuses_arguments_outside_the_mesh():
    q, faces, sign = _mesh("ties")
    bad = faces.copy()
    bad[3, 2] = len(q)
    with pytest.raises(ValueError, match="outside the mesh"):
        _face_walk.encode(q, sign, bad)
    with pytest.raises(ValueError, match="canonical"):
        _face_walk.encode(q, sign, faces[::-1].copy())  # not sorted
    bad = faces.copy()
    bad[0, 2] = bad[0, 1]
    with pytest.raises(ValueError, match="equal"):
        _face_walk.encode(q, sign, bad)
    with pytest.raises(ValueError, match="sign"):
        _face_walk.decode(q, 0, len(faces), b"")


def test_decode_and_its_reference_read_a_block_alike():
    """``decode_reference`` (what tests/bench/connectivity.py times against) gives ``decode``'s faces."""
    q, faces, _ = _mesh("creature")
    block = connectivity.pack(connectivity.Connectivity(faces, q / 1023.0, 10))
    fixed, streams = connectivity._split(block)
    args = (streams[1], connectivity.places(streams[0], len(q), fixed[2]), fixed[0], 1 if fixed[3] else -1)
    assert np.array_equal(face_walk.decode(*args), face_walk.decode_reference(*args))
    assert np.array_equal(face_walk.decode(*args), faces)
