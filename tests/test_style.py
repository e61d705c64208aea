"""The code style CI holds us to: ruff for Python, clang-format for C."""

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
