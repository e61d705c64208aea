"""geovideo batch: a library of clips, here and on a Dask LocalCluster, resumable, the same
bytes as geovideo encode."""

from __future__ import annotations

import numpy as np
import pytest

from geovideo.codec import mesh
from geovideo.codec.mesh import synthetic
from geovideo.player import batch, cli

OPTIONS = ["--size", "32", "--cut-rounds", "1", "--backend", "numpy", "--workers", "1", "--precision", "10"]


@pytest.fixture(scope="module")
def library(tmp_path_factory):
    """Two small clips as OBJ folders, one of them of several parts, and a folder that is not a clip."""
    root = tmp_path_factory.mktemp("library")
    for name, (v, f) in {"creature": synthetic.creature(6, 2), "parts": synthetic.multi_part_creature(6, 2)}.items():
        (root / name).mkdir()
        for t in range(len(v)):
            mesh.write_obj(root / name / f"{t:02d}.obj", v[t], f)
    (root / "notes").mkdir()
    (root / "notes" / "readme.txt").write_text("not a mesh")
    return root


def test_batch_here_is_resumable_and_encodes_as_encode_does(library, tmp_path, capsys):
    out = tmp_path / "out"
    assert cli.main(["batch", str(library / "*"), "-o", str(out), *OPTIONS]) == 1  # one entry is no clip
    err = capsys.readouterr().err
    assert "notes: failed: " in err and "done: 2 encoded, 1 failed, 0 skipped" in err
    assert sorted(p.name for p in out.iterdir()) == ["creature.gvs", "parts.gvs"]  # no .part left behind
    assert cli.main(["encode", str(library / "parts"), "-o", str(tmp_path / "one.gvs"), *OPTIONS, "-q"]) == 0
    assert (out / "parts.gvs").read_bytes() == (tmp_path / "one.gvs").read_bytes()
    stamp = (out / "creature.gvs").stat().st_mtime_ns
    manifest = tmp_path / "clips.txt"  # lines relative to the manifest's folder, or absolute
    (tmp_path / "creature").symlink_to(library / "creature")
    manifest.write_text(f"# two clips\ncreature\n{library / 'parts'}  # the one with eyes\n")
    assert cli.main(["batch", str(manifest), "-o", str(out), *OPTIONS]) == 0
    assert "2 clips, 2 already done, 0 to encode" in capsys.readouterr().err
    assert (out / "creature.gvs").stat().st_mtime_ns == stamp
    (out / "creature.gvs").write_bytes((out / "creature.gvs").read_bytes()[:300])  # a stopped write: redone
    assert not batch.done(out / "creature.gvs")
    assert cli.main(["batch", str(manifest), "-o", str(out), *OPTIONS]) == 0
    assert batch.done(out / "creature.gvs")
    with pytest.raises(ValueError, match="no clips"):
        batch.clips([str(library / "nothing-*")])
    assert batch.clips([str(library / "creature"), str(library / "parts")]) == [str(library / "creature"),
                                                                              str(library / "parts")]  # fmt: skip


def test_batch_on_a_local_cluster_writes_the_same_bytes(library, tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as lc:
        assert cli.main(["batch", str(library / "[cp]*"), "-o", str(tmp_path / "cluster"), "--scheduler",
                         lc.scheduler_address, *OPTIONS, "-q"]) == 0  # fmt: skip
    assert cli.main(["batch", str(library / "[cp]*"), "-o", str(tmp_path / "here"), *OPTIONS, "-q"]) == 0
    for name in ("creature.gvs", "parts.gvs"):
        assert (tmp_path / "cluster" / name).read_bytes() == (tmp_path / "here" / name).read_bytes()
    assert np.all([p.stat().st_size > 0 for p in (tmp_path / "cluster").iterdir()])


def test_encode_sends_the_gofs_to_a_local_cluster_and_writes_the_same_bytes(library, tmp_path):
    distributed = pytest.importorskip("distributed")
    at = OPTIONS.index("--workers")
    options = [*OPTIONS[:at], *OPTIONS[at + 2 :], "--gof", "2"]  # three GOFs
    here, there = tmp_path / "here.gvs", tmp_path / "there.gvs"
    assert cli.main(["encode", str(library / "parts"), "-o", str(here), *options, "--workers", "1", "-q"]) == 0
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as lc:
        assert cli.main(["encode", str(library / "parts"), "-o", str(there), "--scheduler", lc.scheduler_address,
                         *options, "-q"]) == 0  # fmt: skip
    assert there.read_bytes() == here.read_bytes()


def test_encode_with_a_scheduler_that_is_not_there_is_one_line(library, tmp_path):
    pytest.importorskip("distributed")
    with pytest.raises(SystemExit, match="--scheduler tcp://127.0.0.1:9"):
        cli.main(["encode", str(library / "creature"), "-o", str(tmp_path / "x.gvs"), *OPTIONS, "--scheduler",
                  "tcp://127.0.0.1:9", "-q"])  # fmt: skip
    assert not list(tmp_path.glob("x.gvs*"))


def test_a_worker_without_the_device_is_one_line(library, tmp_path, monkeypatch):
    distributed = pytest.importorskip("distributed")
    from geovideo.codec import cl, encode

    def absent(name):
        raise cl.DeviceError("no OpenCL platform")

    monkeypatch.setattr(encode, "named_transform", absent)  # the workers are threads of this process
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as lc:
        with pytest.raises(SystemExit, match="a worker's transform: no OpenCL platform"):
            cli.main(["encode", str(library / "creature"), "-o", str(tmp_path / "x.gvs"), "--scheduler",
                      lc.scheduler_address, *OPTIONS, "-q"])  # fmt: skip
    assert not list(tmp_path.glob("x.gvs*"))
