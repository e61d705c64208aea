"""Long clips in bounded memory: frames read or sampled on demand give what the held arrays
give, and the encoder writes the same bytes from them as from arrays."""

import concurrent.futures
import io
import multiprocessing
import threading

import numpy as np
import pytest

from geovideo.codec import encode, geometry_video, mesh, post
from geovideo.codec.errors import MeshError
from geovideo.codec.mesh import synthetic
from geovideo.codec.transform import NumpyTransform


@pytest.fixture(scope="module")
def cached(tmp_path_factory, creature):
    """The creature as an OBJ + PC2, and its frames as held float64."""
    folder = tmp_path_factory.mktemp("cached")
    mesh.write_obj(folder / "c.obj", creature.vertices[0], creature.faces)
    mesh.write_pc2(folder / "c.pc2", creature.vertices)
    return folder, creature.vertices.astype(np.float32).astype(np.float64)


def test_a_point_cache_indexes_like_the_array_it_holds(cached):
    folder, held = cached
    seq = mesh.load(folder)
    assert isinstance(seq.vertices, mesh.FileFrames)
    assert seq.vertices.shape == held.shape and len(seq.vertices) == len(held)
    for key in (3, -1, slice(2, 9), slice(None, None, 5), slice(7, 2, -2), np.array([4, 1, 1, 15]),
                np.arange(16) % 3 == 0, (5, slice(10, 20)), (slice(0, 4), np.array([0, 7]), 2)):  # fmt: skip
        np.testing.assert_array_equal(seq.vertices[key], held[key], err_msg=str(key))
    np.testing.assert_array_equal(np.asarray(seq.vertices), held)
    picked = np.array([9, 0, 4])
    np.testing.assert_array_equal(np.asarray(mesh.columns(seq.vertices, picked)), held[:, picked])
    with pytest.raises(IndexError):
        seq.vertices[16]
    with pytest.raises(IndexError):
        seq.vertices[np.array([0, 16])]


def test_a_point_cache_cut_short_after_opening_is_a_mesh_error(cached, tmp_path):
    folder, held = cached
    (tmp_path / "c.obj").write_bytes((folder / "c.obj").read_bytes())
    mesh.write_pc2(tmp_path / "c.pc2", held)
    seq = mesh.load(tmp_path)
    data = (tmp_path / "c.pc2").read_bytes()
    (tmp_path / "c.pc2").write_bytes(data[: len(data) // 2])
    with pytest.raises(MeshError, match="cut short, frame 11 is missing"):
        seq.vertices[10:]


def test_a_lazy_conversion_is_the_held_one(cached):
    folder, _ = cached
    seq = mesh.load(folder)
    held = geometry_video.convert(seq, 32, cut_rounds=2)
    lazy = geometry_video.convert(seq, 32, cut_rounds=2, lazy=True)
    assert isinstance(lazy.frames, mesh.Frames) and isinstance(lazy.positions, mesh.Frames)
    np.testing.assert_array_equal(np.asarray(lazy.frames), held.frames)
    np.testing.assert_array_equal(lazy.frames[5:11], held.frames[5:11])
    np.testing.assert_array_equal(np.asarray(lazy.positions, np.float32), held.positions)


def test_a_clip_file_saves_and_loads_frames_on_demand(converted, tmp_path):
    geometry_video.save(tmp_path / "c.npz", converted)
    held = geometry_video.load(tmp_path / "c.npz")
    lazy = geometry_video.load(tmp_path / "c.npz", lazy=True)
    assert isinstance(lazy.frames, mesh.FileFrames) and isinstance(lazy.positions, mesh.FileFrames)
    np.testing.assert_array_equal(held.frames, converted.frames)
    np.testing.assert_array_equal(np.asarray(lazy.frames), converted.frames)
    np.testing.assert_array_equal(lazy.frames[[3, 0]], converted.frames[[3, 0]])
    np.testing.assert_array_equal(np.asarray(lazy.positions), converted.positions)
    # a compressed clip file cannot be read in place: it loads whole
    with np.load(tmp_path / "c.npz") as z:
        np.savez_compressed(tmp_path / "z.npz", **{k: z[k] for k in z.files})
    packed = geometry_video.load(tmp_path / "z.npz", lazy=True)
    assert isinstance(packed.frames, np.ndarray)
    np.testing.assert_array_equal(packed.frames, converted.frames)


def test_a_clip_file_cut_short_is_a_mesh_error(converted, tmp_path):
    geometry_video.save(tmp_path / "c.npz", converted)
    data = (tmp_path / "c.npz").read_bytes()
    (tmp_path / "c.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(MeshError):
        geometry_video.load(tmp_path / "c.npz", lazy=True)


@pytest.mark.parametrize("workers", [1, 2])
def test_the_encoder_writes_the_same_bytes_from_frames_on_demand(cached, workers):
    folder, _ = cached
    lazy = geometry_video.convert(mesh.load(folder), 32, cut_rounds=2, lazy=True)
    held = geometry_video.GeometryVideo(np.asarray(lazy.frames), lazy.vertices, lazy.partners, lazy.features,
                                        connectivity=lazy.connectivity,
                                        positions=np.asarray(lazy.positions))  # fmt: skip

    def encoded(gv, out=None):
        side = post.side_info(gv.frames, gv.features)
        options = dict(gof_size=6, transform=NumpyTransform(), workers=workers, side=side,
                       source=encode.Source(gv.connectivity, gv.positions))  # fmt: skip
        if out is None:
            return encode.encode_clip(gv.frames, gv.vertices, **options)
        return encode.write_clip(out, gv.frames, gv.vertices, **options)

    want = encoded(held)
    assert encoded(lazy) == want
    out = io.BytesIO()
    assert encoded(lazy, out) == len(want) and out.getvalue() == want


def test_gofs_coded_in_other_processes_are_the_same_bytes(converted):
    gv = converted
    options = dict(gof_size=4, transform=NumpyTransform(), side=post.side_info(gv.frames, gv.features),
                   source=encode.Source(gv.connectivity, gv.positions, 12))  # fmt: skip
    want = encode.encode_clip(gv.frames, gv.vertices, **options)
    with concurrent.futures.ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        assert encode.encode_clip(gv.frames, gv.vertices, workers=2, executor=pool, **options) == want


def test_payloads_past_the_spool_go_to_a_file_and_come_back(monkeypatch):
    frames = synthetic.wobbling_sphere(20, 32)
    want = encode.encode_clip(frames, gof_size=4, transform=NumpyTransform())
    monkeypatch.setattr(encode, "SPOOL_BYTES", 1000)
    assert encode.encode_clip(frames, gof_size=4, transform=NumpyTransform()) == want


def test_the_pool_makes_items_only_as_far_ahead_as_it_has_threads():
    made, done, lock, worst = [0], [0], threading.Lock(), [0]

    def items():
        for k in range(40):
            with lock:
                made[0] += 1
                worst[0] = max(worst[0], made[0] - done[0])
            yield k

    with encode._Pool(3) as pool:
        for k, x in enumerate(encode._ahead(pool.submit, lambda x: x * x, ((k,) for k in items()), 3)):
            assert x == k * k
            done[0] += 1
    assert worst[0] <= 4  # 3 under way, and the one being made
