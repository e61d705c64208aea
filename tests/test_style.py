"""The code style CI holds us to: ruff for Python, clang-format for C, the layers' import contracts."""

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(shutil.which("ruff") is None, reason="ruff not installed")
def test_python_is_ruff_clean():
    for args in (["check"], ["format", "--check"]):
        out = subprocess.run(["ruff", *args, str(ROOT)], capture_output=True, text=True)
        assert out.returncode == 0, out.stdout + out.stderr


@pytest.mark.skipif(shutil.which("clang-format") is None, reason="clang-format not installed")
def test_c_is_clang_formatted():
    sources = sorted(str(p) for p in ROOT.glob("codec/c/*.[ch]")) + sorted(str(p) for p in ROOT.glob("tests/fuzz/*.c"))
    out = subprocess.run(["clang-format", "--dry-run", "-Werror", *sources], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[:2000]


def _codec_layers() -> set[str]:
    import tomllib

    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    (codec,) = [c for c in config["contracts"] if c.get("containers") == ["geovideo.codec"]]
    return {name.strip() for layer in codec["layers"] for name in layer.split("|")}


def test_every_codec_module_is_in_a_layer():
    """A module the contract does not name would be free to import anything."""
    children = {p.stem for p in (ROOT / "codec").glob("*.py") if p.stem != "__init__"}
    children |= {p.parent.name for p in (ROOT / "codec").glob("*/__init__.py")}
    assert children == _codec_layers()


@pytest.mark.skipif(shutil.which("lint-imports") is None, reason="import-linter not installed")
def test_each_layer_imports_only_those_below_it():
    out = subprocess.run(["lint-imports", "--no-cache"], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-2000:]


@pytest.mark.skipif(shutil.which("mypy") is None, reason="mypy not installed")
def test_codec_and_net_type_check(tmp_path):
    """mypy over geovideo.codec and geovideo.net, as installed: the repository's folders are
    mapped onto the package's names (pyproject's package-dir) through links."""
    (tmp_path / "geovideo").mkdir()
    for name in ("codec", "net", "player"):
        (tmp_path / "geovideo" / name).symlink_to(ROOT / name, target_is_directory=True)
    args = ["mypy", "--config-file", str(ROOT / "pyproject.toml"), "--cache-dir", str(tmp_path / "cache"),
            "-p", "geovideo.codec", "-p", "geovideo.net"]  # fmt: skip
    out = subprocess.run(args, capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-2000:]
