"""The connectivity block's face walk in C (c/face_walk.c) against its Python reference
(``face_walk._walk``): the same ranks and escapes from the same faces, and from any ranks the
same faces or the same error."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from geovideo.codec import FormatError, mesh
from geovideo.codec.mesh import synthetic
from geovideo.codec.source import _face_walk, connectivity, face_walk


def _mesh(kind: str):
    """(q, canonical faces, sign) of a small mesh: a sphere-like creature in a parametrization
    of its own, or a grid whose places are coarse enough to tie."""
    if kind == "creature":
        v, f = synthetic.creature(2, 2)
        seq = mesh.Sequence(v, f)
        rng = np.random.default_rng(3)
        q = rng.integers(0, 1 << 10, (seq.vertices.shape[1], 2))  # any places: the walk must not care
        faces = seq.faces
    else:
        n = 9
        idx = np.arange(n * n).reshape(n, n)
        a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
        faces = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])
        yy, xx = np.divmod(np.arange(n * n), n)
        q = np.stack([xx // 2, yy // 2], 1)  # four vertices to a place: ties and escapes
    faces, _ = connectivity.canonical(faces)
    return q.astype(np.int64), faces, connectivity.orientation(q, faces)


def _reference(q, faces, sign):
    a = np.ascontiguousarray(faces[:, 0])
    return face_walk._walk(q, a, face_walk._candidates(q, 2 * q[a], a, None, sign), sign, faces=faces)


@pytest.mark.parametrize("kind", ["creature", "ties"])
def test_the_c_walk_encodes_and_decodes_as_the_reference(kind):
    q, faces, sign = _mesh(kind)
    a = np.ascontiguousarray(faces[:, 0])
    code, esc = _reference(q, faces, sign)
    ranks, escapes = _face_walk.encode(q, a, face_walk._near(q, a, sign), sign, faces)
    assert ranks == code and np.frombuffer(escapes, np.int64).tolist() == esc
    back = _face_walk.decode(q, a, face_walk._near(q, a, sign), sign, ranks, escapes)
    assert np.array_equal(np.frombuffer(back, np.int64).reshape(-1, 3), faces)


@settings(max_examples=80, deadline=None)
@given(data=st.data())
def test_any_ranks_give_the_references_faces_or_its_error(data):
    q, faces, sign = _mesh(data.draw(st.sampled_from(["creature", "ties"])))
    a = np.ascontiguousarray(faces[:, 0])
    code, esc = _reference(q, faces, sign)
    ranks = bytearray(code)
    for _ in range(data.draw(st.integers(1, 6))):
        ranks[data.draw(st.integers(0, len(ranks) - 1))] = data.draw(st.sampled_from([0, 1, 2, 5, 30, 254, 255]))
    if data.draw(st.booleans()):
        ranks = ranks[: data.draw(st.integers(0, len(ranks)))]
    escapes = np.asarray(esc + data.draw(st.lists(st.integers(0, len(q)), max_size=3)), np.int64)
    try:
        want = face_walk._walk(q, a, face_walk._candidates(q, 2 * q[a], a, None, sign), sign, ranks=bytes(ranks),
                               escapes=escapes.tolist())  # fmt: skip
    except FormatError as e:
        want = str(e)
    got = _face_walk.decode(q, a, face_walk._near(q, a, sign), sign, bytes(ranks), escapes)
    if isinstance(got, int):
        assert f"connectivity block: {face_walk.DECODE_ERRORS[got]}" == want
    else:
        assert np.array_equal(np.frombuffer(got, np.int64).reshape(-1, 3), want)


def test_the_c_walk_refuses_arguments_outside_the_mesh():
    q, faces, sign = _mesh("ties")
    a = np.ascontiguousarray(faces[:, 0])
    near = face_walk._near(q, a, sign)
    with pytest.raises(ValueError):
        _face_walk.encode(q, a, near[:-1], sign, faces)  # sizes disagree
    bad = faces.copy()
    bad[3, 2] = len(q)
    with pytest.raises(ValueError, match="outside the mesh"):
        _face_walk.encode(q, a, near, sign, bad)
    with pytest.raises(ValueError, match="outside the mesh"):
        _face_walk.decode(q, np.full_like(a, len(q)), near, sign, b"", np.zeros(0, np.int64))


def test_decode_and_its_reference_read_a_block_alike():
    """``decode_reference`` (what tests/bench/connectivity.py times against) gives ``decode``'s faces."""
    q, faces, _ = _mesh("creature")
    block = connectivity.pack(connectivity.Connectivity(faces, q / 1023.0, 10))
    fixed, streams = connectivity._split(block)
    args = (streams[1:4], connectivity.places(streams[0], len(q), fixed[2]), fixed[0], 1 if fixed[3] else -1)
    assert np.array_equal(face_walk.decode(*args), face_walk.decode_reference(*args))
    assert np.array_equal(face_walk.decode(*args), faces)
