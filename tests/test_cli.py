"""The command line, called as a user would (through main(), and once as a process)."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from geovideo.codec import synthetic
from geovideo.player.cli import main


@pytest.fixture
def clip(tmp_path):
    path = tmp_path / "clip.npz"
    np.savez(path, frames=synthetic.wobbling_sphere(20, 24), vertices=np.int64(400))
    return path


def test_encode_info_decode(clip, tmp_path, capsys):
    gvs, out = tmp_path / "c.gvs", tmp_path / "d.npz"
    assert main(["encode", str(clip), "-o", str(gvs), "--max-bpv", "8", "--gof", "8", "--backend", "numpy"]) == 0
    assert "transform GOF 1/3" in capsys.readouterr().err
    assert main(["info", str(gvs)]) == 0
    text = capsys.readouterr().out
    assert "frames 20" in text and "grid 24x24" in text and "GOF   2:  4 frames" in text
    assert main(["decode", str(gvs), "-o", str(out), "--bpv", "2", "--backend", "numpy"]) == 0
    bpv = float(capsys.readouterr().err.split("bytes (")[1].split(" bpv")[0])
    assert 1.8 <= bpv <= 2.0
    with np.load(out) as z:
        assert z["frames"].shape == (20, 24, 24, 3) and int(z["vertices"]) == 400
    assert main(["decode", str(gvs), "-o", str(out), "--fraction", "0", "--backend", "numpy"]) == 0


def test_bad_inputs_give_clear_errors(tmp_path, capsys):
    junk = tmp_path / "junk.gvs"
    junk.write_bytes(b"\x00" * 100)
    assert main(["info", str(junk)]) == 2
    assert "malformed stream: not a .gvs file" in capsys.readouterr().err
    assert main(["info", str(tmp_path / "missing.gvs")]) == 2
    assert "No such file" in capsys.readouterr().err
    np.savez(tmp_path / "nofr.npz", other=np.zeros(3))
    with pytest.raises(SystemExit, match="no 'frames'"):
        main(["encode", str(tmp_path / "nofr.npz"), "-o", str(tmp_path / "x.gvs")])
    np.savez(tmp_path / "flat.npz", frames=np.zeros((3, 4, 4), np.float32))
    with pytest.raises(SystemExit, match=r"\(T, H, W, 3\)"):
        main(["encode", str(tmp_path / "flat.npz"), "-o", str(tmp_path / "x.gvs")])
    with pytest.raises(SystemExit, match="fraction"):
        main(["decode", str(junk), "-o", str(tmp_path / "x.npz"), "--fraction", "2"])


def test_help_explains_every_subcommand():
    out = subprocess.run([sys.executable, "-m", "geovideo.player.cli", "--help"], capture_output=True, text=True)
    assert out.returncode == 0
    for word in ("encode", "info", "decode", "demo"):
        assert word in out.stdout


def test_demo_runs(capsys):
    assert main(["demo", "--frames", "16", "--size", "32"]) == 0
    table = capsys.readouterr().out.splitlines()
    assert table[0].split() == ["bpv", "bytes", "RMS", "error", "%", "diag"]
    errors = [float(line.split()[2]) for line in table[1:]]
    assert errors == sorted(errors, reverse=True)


def test_readme_and_ci_run_the_same_test_command():
    root = Path(__file__).resolve().parents[1]
    ci = [line for line in (root / ".ci/run").read_text().splitlines() if "pytest" in line]
    assert ci and ci[-1].strip() in (root / "README.md").read_text()
