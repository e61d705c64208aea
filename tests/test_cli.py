"""The command line, called as a user would (through main(), and once as a process)."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from geovideo.codec import GvsFile, container
from geovideo.codec.mesh import synthetic
from geovideo.codec.source import connectivity
from geovideo.player.cli import main


@pytest.fixture
def clip(tmp_path):
    path = tmp_path / "clip.npz"
    np.savez(path, frames=synthetic.wobbling_sphere(20, 24), vertices=np.int64(400))
    return path


def refused(capsys, argv: list[str], message: str) -> None:
    """``main(argv)`` stops at the parser (exit status 2) with ``message`` on stderr."""
    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == 2 and message in capsys.readouterr().err


def test_encode_info_decode(clip, tmp_path, capsys):
    gvs, out = tmp_path / "c.gvs", tmp_path / "d.npz"
    assert main(["encode", str(clip), "-o", str(gvs), "--max-bpv", "8", "--gof", "8", "--backend", "numpy"]) == 0
    assert "transform GOF 1/3" in capsys.readouterr().err
    assert main(["encode", str(clip), "-o", str(gvs), "--size", "32", "--max-bpv", "8", "--gof", "8", "--backend",
                 "numpy", "-q"]) == 0  # fmt: skip
    assert "--size applies to MESHES only and is ignored" in capsys.readouterr().err
    assert main(["info", str(gvs)]) == 0
    text = capsys.readouterr().out
    assert "frames 20" in text and "grid 24x24" in text and "GOF   2:  4 frames" in text
    assert f"format version {container.VERSION}" in text
    assert main(["decode", str(gvs), "-o", str(out), "--bpv", "2", "--backend", "numpy"]) == 0
    bpv = float(capsys.readouterr().err.split("bytes (")[1].split(" bpv")[0])
    assert 1.8 <= bpv <= 2.0
    with np.load(out) as z:
        assert z["frames"].shape == (20, 24, 24, 3) and int(z["vertices"]) == 400
    assert main(["decode", str(gvs), "-o", str(out), "--fraction", "0", "--backend", "numpy"]) == 0
    capsys.readouterr()
    assert main(["decode", str(gvs), "-o", str(out), "--bpv", "0.01", "--backend", "numpy"]) == 0  # below the index
    assert "note: 0.01 bpv is below the" in capsys.readouterr().err


def test_an_opencl_device_that_is_not_there_is_one_line(clip, tmp_path, monkeypatch, capsys):
    gvs = tmp_path / "c.gvs"
    assert main(["encode", str(clip), "-o", str(gvs), "-q", "--backend", "numpy"]) == 0
    monkeypatch.setenv("GEOVIDEO_CL_DEVICE", "no-such-device-anywhere")
    with pytest.raises(SystemExit, match="geovideo: error: --backend opencl: .*(matches no device|no OpenCL platform)"):
        main(["decode", str(gvs), "-o", str(tmp_path / "x.npz"), "--backend", "opencl"])
    from geovideo.codec import cl

    if cl.available():  # the default backend: the same one line, where a platform exists to name devices of
        capsys.readouterr()
        assert main(["decode", str(gvs), "-o", str(tmp_path / "x.npz")]) == 2
        assert capsys.readouterr().err.startswith("geovideo: error: GEOVIDEO_CL_DEVICE='no-such-device")


def test_a_device_that_compiles_nothing_is_a_one_line_warning(clip, tmp_path, monkeypatch, capsys):
    """Where OpenCL runs nothing (``cl.unusable``), the default backend is numpy, said once, on one line."""
    from geovideo.codec import cl
    from geovideo.codec.transform import dwt_cl

    def fails():
        raise cl.KernelError("dwt.cl does not build on a test device")

    monkeypatch.setattr(cl, "available", lambda: True)
    monkeypatch.setattr(dwt_cl, "OpenCLTransform", fails)
    monkeypatch.setattr(cl, "unusable", lambda: "a test device compiles no OpenCL kernel")
    assert main(["encode", str(clip), "-o", str(tmp_path / "c.gvs"), "--max-bpv", "2", "-q"]) == 0
    err = capsys.readouterr().err
    assert "geovideo: warning: a test device compiles no OpenCL kernel; decoding on numpy instead (the README" in err
    assert "default_transform()" not in err  # no source line quoted
    with pytest.raises(
        SystemExit, match=r"^geovideo: error: --backend opencl: a test device compiles no OpenCL kernel$"
    ):
        main(["encode", str(clip), "-o", str(tmp_path / "d.gvs"), "-q", "--backend", "opencl"])


def test_bad_inputs_give_clear_errors(tmp_path, capsys):
    junk = tmp_path / "junk.gvs"
    junk.write_bytes(b"\x00" * 100)
    assert main(["info", str(junk)]) == 2
    assert "malformed stream: not a .gvs file" in capsys.readouterr().err
    assert main(["info", str(tmp_path / "missing.gvs")]) == 2
    assert capsys.readouterr().err == f"geovideo: error: {tmp_path / 'missing.gvs'}: No such file or directory\n"
    np.savez(tmp_path / "nofr.npz", other=np.zeros(3))
    assert main(["encode", str(tmp_path / "nofr.npz"), "-o", str(tmp_path / "x.gvs")]) == 2
    assert "nofr.npz: no 'frames' array" in capsys.readouterr().err
    np.savez(tmp_path / "flat.npz", frames=np.zeros((3, 4, 4), np.float32))
    assert main(["encode", str(tmp_path / "flat.npz"), "-o", str(tmp_path / "x.gvs")]) == 2
    assert "(T, H, W, 3)" in capsys.readouterr().err
    refused(capsys, ["decode", str(junk), "-o", str(tmp_path / "x.npz"), "--fraction", "2"],
            "argument --fraction: must be in 0.0..1.0, got 2")  # fmt: skip


def test_help_explains_every_subcommand():
    out = subprocess.run([sys.executable, "-m", "geovideo.player.cli", "--help"], capture_output=True, text=True)
    assert out.returncode == 0
    for word in ("encode", "info", "decode", "demo"):
        assert word in out.stdout


def test_a_reader_that_stops_early_ends_the_command_quietly(clip, tmp_path):
    """``geovideo info F | head -1``: the pipe's reader is gone before the command writes, and
    the command exits as Unix tools do (141, nothing on stderr), not with a Broken pipe error."""
    gvs = tmp_path / "c.gvs"
    assert main(["encode", str(clip), "-o", str(gvs), "--max-bpv", "2", "--gof", "8", "--backend", "numpy", "-q"]) == 0
    r, w = os.pipe()
    os.close(r)
    try:
        out = subprocess.run([sys.executable, "-m", "geovideo.player.cli", "info", str(gvs)], stdout=w,
                             stderr=subprocess.PIPE, text=True)  # fmt: skip
    finally:
        os.close(w)
    assert (out.returncode, out.stderr) == (141, "")


def test_readme_and_ci_run_the_same_test_command():
    root = Path(__file__).resolve().parents[1]
    ci = [line for line in (root / ".ci/run").read_text().splitlines() if "pytest" in line]
    assert ci and ci[-1].strip() in (root / "README.md").read_text()


@pytest.fixture(scope="module")
def creature_files(tmp_path_factory):
    """The synthetic creature as an OBJ with a sibling PC2, as a user would hand it over."""
    from geovideo.codec import mesh

    folder = tmp_path_factory.mktemp("creature")
    v, f = synthetic.creature(16, subdivisions=3)
    mesh.write_obj(folder / "creature.obj", v[0], f)
    mesh.write_pc2(folder / "creature.pc2", v)
    return folder / "creature.obj"


def test_convert_encode_decode_eval_end_to_end(creature_files, tmp_path, capsys):
    import json

    from geovideo.codec import mesh

    clip_path, gvs = tmp_path / "clip.npz", tmp_path / "c.gvs"
    assert main(["convert", str(creature_files), "-o", str(clip_path), "--size", "32", "--gof", "8",
                 "--cut-rounds", "2", "--check-frames", "2"]) == 0  # fmt: skip
    err = capsys.readouterr().err
    assert "cut round 1" in err and "stretch" in err and "remeshing error (RMS) over 2 of 16 frames" in err
    assert main(["encode", str(clip_path), "-o", str(gvs), "-q", "--backend", "numpy"]) == 0
    assert main(["info", str(gvs)]) == 0
    text = capsys.readouterr().out
    assert "GOF   1:  8 frames" in text  # the clip's GOF size was used
    assert "side information" in text and "boundary map, feature blocks, smoothing limits" in text
    assert "connectivity" in text and "faces" in text
    assert "KLT component weights (8 frames): 1 1.414 1.414" in text  # a refinement's: see encode.component_weights
    short = tmp_path / "short.gvs"  # GOFs of 12 and 4 frames: a basis and weights for each length
    assert main(["encode", str(clip_path), "-o", str(short), "-q", "--backend", "numpy", "--gof", "12"]) == 0
    assert main(["info", str(short)]) == 0
    text = capsys.readouterr().out
    assert "KLT component weights (12 frames): 1 1.414" in text and "KLT component weights (4 frames): 1 1.414" in text
    source_v, source_f = mesh.read_obj(creature_files)
    src = tmp_path / "source"  # by default the source mesh: its vertex count and order, its triangles
    assert main(["decode", str(gvs), "-o", str(src), "--bpv", "4", "--backend", "numpy"]) == 0
    files = sorted(src.glob("*.obj"))
    assert len(files) == 16 and files[0].name == "frame_0001.obj"
    v, f = mesh.read_obj(files[0])
    assert v.shape == source_v.shape and np.array_equal(f, connectivity.canonical(source_f)[0])
    assert main(["decode", str(gvs), "-o", str(tmp_path / "all.pc2"), "--backend", "numpy"]) == 0
    cache = mesh.read_pc2(tmp_path / "all.pc2", len(source_v))
    assert cache.shape == (16, len(source_v), 3)
    out = tmp_path / "meshes"
    assert main(["decode", str(gvs), "-o", str(out), "--mesh", "grid", "--bpv", "4", "--backend", "numpy"]) == 0
    v, f = mesh.read_obj(sorted(out.glob("*.obj"))[3])
    assert v.shape == (32 * 32, 3) and f.shape == (2 * 31 * 31, 3)
    for spec, same in (("stitch,smooth", True), ("none", False)):  # by default the grid stitched and smoothed
        assert main(["decode", str(gvs), "-o", str(tmp_path / spec), "--mesh", "grid", "--bpv", "4", "--post", spec,
                     "--backend", "numpy"]) == 0  # fmt: skip
        assert np.array_equal(mesh.read_obj(tmp_path / spec / "frame_0004.obj")[0], v) == same, spec
    raw = mesh.read_obj(tmp_path / "none" / "frame_0004.obj")[0]
    assert main(["decode", str(gvs), "-o", str(tmp_path / "ply"), "--format", "ply", "--backend", "numpy"]) == 0
    assert len(list((tmp_path / "ply").glob("*.ply"))) == 16
    for command in (["decode", str(gvs), "-o", str(tmp_path / "x")], ["render", str(gvs), "-o", "x.png"],
                    ["play", str(gvs), "--headless"]):  # fmt: skip
        refused(capsys, [*command, "--bpv", "-1"], "argument --bpv: must be positive, got -1")
    with pytest.raises(SystemExit, match="pc2 needs the source mesh"):
        main(["decode", str(gvs), "-o", str(tmp_path / "g.pc2"), "--mesh", "grid"])
    post = tmp_path / "post"  # with every post-processing step: the faces are the adaptive triangulation
    assert main(["decode", str(gvs), "-o", str(post), "--mesh", "grid", "--bpv", "4", "--post", "all",
                 "--backend", "numpy"]) == 0  # fmt: skip
    v2, f2 = mesh.read_obj(post / "frame_0004.obj")
    assert v2.shape == v.shape and f2.shape == f.shape and np.array_equal(v2, v) and not np.array_equal(v2, raw)
    assert not np.array_equal(f2, f)
    with pytest.raises(SystemExit, match="unknown post-processing step"):
        main(["decode", str(gvs), "-o", str(post), "--post", "sharpen"])
    with pytest.MonkeyPatch.context() as m, pytest.raises(SystemExit, match="no display.*--headless"):
        m.delenv("DISPLAY", raising=False)
        m.delenv("WAYLAND_DISPLAY", raising=False)
        main(["play", str(gvs), "--frames", "2"])
    with pytest.raises(SystemExit, match="--bpv applies to files"):
        main(["play", "http://127.0.0.1:1/c.gvs", "--headless", "--bpv", "1"])
    capsys.readouterr()
    assert main(["eval", str(creature_files), str(gvs), "--bpv", "1", "--samples", "2000", "--frames", "2",
                 "--post", "stitch,smooth", "-q", "--backend", "numpy"]) == 0  # fmt: skip
    assert "post-processing: stitch,smooth" in capsys.readouterr().out
    assert main(["eval", str(creature_files), str(gvs), "--bpv", "0.001,4", "--samples", "500", "--frames", "1", "-q",
                 "--backend", "numpy"]) == 0  # fmt: skip
    said = capsys.readouterr()
    assert "note: 0.001 bpv is below the" in said.err and "note: 4 bpv" not in said.err
    assert "source mesh, post-processing: stitch)" in said.out  # by default stitched only
    rd = tmp_path / "rd.json"
    assert (
        main(
            [
                "eval",
                str(creature_files),
                str(gvs),
                "--bpv",
                "1,8",
                "--samples",
                "5000",
                "--frames",
                "4",
                "--clip",
                str(clip_path),
                "--json",
                str(rd),
                "--mesh",
                "grid",
                "-q",
                "--backend",
                "numpy",
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "RMS fwd" in text and "floor" in text and "grid, post-processing: stitch,smooth)" in text
    table = json.loads(rd.read_text())
    try:
        import matplotlib  # noqa: F401  (the 'plot' extra)

        png = tmp_path / "rd.png"
        assert main(["eval", str(creature_files), str(gvs), "--bpv", "1,8", "--samples", "2000", "--frames", "1",
                     "--plot", str(png), "-q", "--backend", "numpy"]) == 0  # fmt: skip
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    except ImportError:
        pass
    low, high = table["rates"]
    assert low["bpv"] < high["bpv"] and high["rms"] < low["rms"] and table["floor"]["rms"] <= high["rms"] * 1.05
    assert "Infinity" not in rd.read_text() and table["floor"]["bpv"] is None  # strict JSON
    # the source mesh goes past the geometry video's floor (the connectivity of 642 vertices costs 2.5 bpv here)
    args = ["eval", str(creature_files), str(gvs), "--bpv", "2,12", "--samples", "5000", "--frames", "4",
            "--json", str(rd), "-q", "--backend", "numpy"]  # fmt: skip
    assert main([*args, "--workers", "1"]) == 0
    one = json.loads(rd.read_text())["rates"]
    assert one[1]["rms"] < table["floor"]["rms"] / 2
    assert main([*args, "--workers", "3"]) == 0
    assert json.loads(rd.read_text())["rates"] == one  # threads compare frames; the figures do not depend on them
    # encode straight from MESHES (converted on the way)
    assert main(["encode", str(creature_files), "-o", str(tmp_path / "d.gvs"), "--size", "16", "--cut-rounds", "1",
                 "-q", "--backend", "numpy"]) == 0  # fmt: skip


def test_mesh_errors_are_reported(tmp_path, capsys):
    (tmp_path / "a.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n")
    assert main(["convert", str(tmp_path / "a.obj"), "-o", str(tmp_path / "c.npz")]) == 2
    assert "face 1 refers to a vertex outside 1..3" in capsys.readouterr().err
    assert main(["encode", str(tmp_path / "a.obj"), "-o", str(tmp_path / "c.gvs")]) == 2
    assert "face 1 refers to a vertex outside 1..3" in capsys.readouterr().err
    assert not list(tmp_path.glob("c.gvs*"))  # neither the output nor the part written so far
    assert main(["convert", str(tmp_path / "none"), "-o", str(tmp_path / "c.npz")]) == 2
    assert "none: does not exist" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["convert", str(tmp_path / "empty"), "-o", str(tmp_path / "c.npz")]) == 2
    assert "no OBJ or PLY files" in capsys.readouterr().err
    (tmp_path / "b.obj").write_text("v 0 0 0\nv 1 0 0\n# a comment\nv 0 1 zero\nf 1 2 3\n")
    assert main(["convert", str(tmp_path / "b.obj"), "-o", str(tmp_path / "c.npz")]) == 2
    assert "b.obj, line 4: a vertex line" in capsys.readouterr().err
    (tmp_path / "q.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\n\nf 1 2 3 4\nf 1 2 x\n")
    assert main(["convert", str(tmp_path / "q.obj"), "-o", str(tmp_path / "c.npz")]) == 2
    assert "q.obj, line 7: face 2 has an index that is not an integer" in capsys.readouterr().err
    refused(capsys, ["eval", str(tmp_path / "a.obj"), str(tmp_path / "x.gvs"), "--bpv", "one"],
            "argument --bpv: expected a number, got 'one'")  # fmt: skip
    refused(capsys, ["eval", str(tmp_path / "a.obj"), str(tmp_path / "x.gvs"), "--samples", "0"],
            "argument --samples: must be at least 100, got 0")  # fmt: skip


def test_encodes_to_one_output_at_once_do_not_write_into_each_other(clip, tmp_path, monkeypatch):
    """A second encode of the same output runs (and finishes) while the first is under way:
    each writes a part of its own, both succeed, and the output is whole."""
    from geovideo.player import commands

    out = tmp_path / "c.gvs"
    argv = ["encode", str(clip), "-o", str(out), "--max-bpv", "2", "-q", "--backend", "numpy"]
    real, nested = commands.encode_file, []

    def with_another_writer(source, args, f):
        if not nested:
            nested.append(None)
            nested[0] = main(argv)  # the other writer, start to end, inside this one's write
        return real(source, args, f)

    other = tmp_path / "c.gvs.1.part"  # a third writer's, half done, in another process
    other.write_bytes(b"another encode, half done")
    monkeypatch.setattr(commands, "encode_file", with_another_writer)
    assert main(argv) == 0 and nested == [0]
    assert other.read_bytes() == b"another encode, half done"
    assert GvsFile(out).complete
    assert [p.name for p in tmp_path.glob("c.gvs.*part")] == [other.name]  # ours are gone


def test_encode_refuses_bad_options_before_any_work(clip, tmp_path, monkeypatch, capsys):
    from geovideo.player import commands

    monkeypatch.setattr(commands.geometry_video, "load", lambda *a: pytest.fail("worked before checking"))
    refused(capsys, ["encode", str(clip), "-o", str(tmp_path / "x.gvs"), "--max-bpv", "-1"],
            "argument --max-bpv: must be positive, got -1")  # fmt: skip
    refused(capsys, ["encode", str(clip), "-o", str(tmp_path / "x.gvs"), "--precision", "2"],
            "argument --precision: must be 0 or 4..24 bits, got 2")  # fmt: skip
    refused(capsys, ["encode", str(clip), "-o", str(tmp_path / "x.gvs"), "--precision", "25"],
            "argument --precision: must be in 0..24, got 25")  # fmt: skip
    refused(capsys, ["encode", str(clip), "-o", str(tmp_path / "x.gvs"), "--workers", "0"],
            "argument --workers: must be in 1..256, got 0")  # fmt: skip
    with pytest.raises(SystemExit, match="nowhere does not exist"):
        main(["encode", str(clip), "-o", str(tmp_path / "nowhere" / "x.gvs")])
    with pytest.raises(SystemExit, match="is a folder; -o names the file to write"):
        main(["encode", str(clip), "-o", str(tmp_path)])
    with pytest.raises(SystemExit, match="nowhere does not exist"):
        main(["convert", str(clip), "-o", str(tmp_path / "nowhere" / "x.npz")])


def test_eval_plot_without_matplotlib_says_which_extra(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib now raises ImportError
    with pytest.raises(SystemExit, match=r"pip install 'geovideo\[plot\]'"):
        main(["eval", str(tmp_path / "a.obj"), str(tmp_path / "x.gvs"), "--plot", str(tmp_path / "rd.png")])


def test_a_file_cut_short_decodes_what_it_holds(clip, tmp_path, capsys):
    gvs = tmp_path / "c.gvs"
    assert main(["encode", str(clip), "-o", str(gvs), "--gof", "8", "--backend", "numpy", "-q"]) == 0
    from geovideo.codec import GvsFile

    whole = GvsFile(gvs)
    cut = tmp_path / "cut.gvs"
    g = whole.gofs[1]
    cut.write_bytes(gvs.read_bytes()[: g.offset + g.length // 2])  # GOF 1 half there, GOF 2 missing
    capsys.readouterr()
    assert main(["info", str(cut)]) == 0
    assert f"GOF 1 holds {g.length // 2} of its {g.length} bytes, GOF 2 nothing" in capsys.readouterr().err
    out = tmp_path / "d.npz"
    assert main(["decode", str(cut), "-o", str(out), "--mesh", "grid", "--backend", "numpy"]) == 0
    assert "16 frames" in capsys.readouterr().err
    full = tmp_path / "full.npz"
    assert main(["decode", str(gvs), "-o", str(full), "--mesh", "grid", "--backend", "numpy"]) == 0
    with np.load(out) as a, np.load(full) as b:
        assert a["frames"].shape == (16, 24, 24, 3)
        assert np.array_equal(a["frames"][:8], b["frames"][:8])  # GOF 0 whole, as from the complete file
    with pytest.raises(SystemExit, match="does not hold"):
        main(["render", str(cut), "--frame", "17", "-o", str(tmp_path / "x.png")])


def test_network_errors_are_one_line(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # where --out's default would go
    assert main(["play", "http://127.0.0.1:9/x.gvs", "--headless", "--frames", "2"]) == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if not line.startswith("geovideo: warning:")]
    assert len(lines) == 1 and lines[0].startswith("geovideo: error: http://127.0.0.1:9/x.gvs: gave up")
    assert not list(tmp_path.iterdir())  # no empty ./frames left behind


def test_ctrl_c_is_one_line(monkeypatch, capsys):
    from geovideo.player import commands

    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(commands, "cmd_info", interrupted)
    assert main(["info", "x.gvs"]) == 130
    assert capsys.readouterr().err == "geovideo: interrupted\n"


def test_without_an_opencl_device_the_grid_plays_unsmoothed_unless_asked(clip, tmp_path, monkeypatch, capsys):
    from geovideo.player import play

    gvs = tmp_path / "c.gvs"
    assert main(["encode", str(clip), "-o", str(gvs), "-q", "--backend", "numpy"]) == 0
    asked = []
    monkeypatch.setattr(play, "play", lambda *a, **kw: asked.append(kw["steps"]) or play.PlayStats())
    base = ["play", str(gvs), "--headless", "--frames", "2", "--out", str(tmp_path / "f"), "--backend", "numpy"]
    capsys.readouterr()
    assert main(base) == 0
    assert asked[-1] == ("stitch",) and "the grid plays stitched, not smoothed" in capsys.readouterr().err
    assert main(base + ["--post", "stitch,smooth"]) == 0
    assert asked[-1] == ("stitch", "smooth") and "not smoothed" not in capsys.readouterr().err
