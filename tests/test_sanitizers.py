"""The C cores under AddressSanitizer and UBSan, built apart from Python (their fuzzing
harnesses in tests/fuzz/): with clang, libFuzzer searches for 20 s per harness; with GCC,
tests/fuzz/replay.c feeds each harness valid streams and a fixed sequence of random inputs.
Skipped, with the reason, where no compiler here builds with the sanitizers."""

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
C = ROOT / "codec" / "c"
FUZZ = ROOT / "tests" / "fuzz"
FLAGS = ["-g", "-O1", "-std=c11", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror", "-fsanitize=address,undefined",
         "-fno-sanitize-recover=undefined", "-fno-omit-frame-pointer", f"-I{C}"]  # fmt: skip
HARNESSES = {"speck": ["speck.c", "speck_encode.c", "speck_decode.c"], "geometry": ["geometry.c"],
             "triangulate": ["triangulate.c"], "face_walk": ["face_walk.c"], "vertices": ["vertices.c"],
             "smooth": ["smooth.c"], "dwt": ["dwt.c"]}  # fmt: skip


def _compiler(tmp: Path) -> tuple[str, bool] | None:
    """(compiler, has libFuzzer) that links a sanitized program here, or None."""
    probe = tmp / "probe.c"
    probe.write_text("int LLVMFuzzerTestOneInput(const unsigned char *d, unsigned long n) { return d && n; }\n")
    for cc, fuzzer in (("clang", True), ("clang", False), ("gcc", False), ("cc", False)):
        if shutil.which(cc) is None:
            continue
        extra = ["-fsanitize=fuzzer"] if fuzzer else [str(FUZZ / "replay.c")]
        out = subprocess.run([cc, *FLAGS, *extra, str(probe), "-o", str(tmp / "probe")], capture_output=True)
        if out.returncode == 0:
            return cc, fuzzer
    return None


@pytest.fixture(scope="module")
def toolchain(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sanitizers")
    found = _compiler(tmp)
    if found is None:
        pytest.skip("no C compiler here links with -fsanitize=address,undefined: the sanitizer runs are skipped")
    return tmp, *found


def _seeds(name: str, folder: Path) -> list[Path]:
    """Inputs that reach deep: for SPECK, real streams (shape bytes as the harness reads them)."""
    folder.mkdir()
    seeds = []
    if name == "speck":
        from geovideo.codec import speck

        rng = np.random.default_rng(7)
        for t, h, w in ((1, 8, 8), (3, 17, 5), (5, 24, 24)):
            coeffs = rng.laplace(0, 40, (3, t, h, w)).astype(np.float32)
            data, _ = speck.encode(coeffs)
            header = bytes([t - 1, h - 1, w - 1, 0x7E])  # shape, range coded, cut at the end
            for cut in (len(data), len(data) // 3):
                seeds.append(folder / f"{t}x{h}x{w}-{cut}")
                seeds[-1].write_bytes(header + data[:cut])
    if name == "face_walk":  # small grids' streams, laid out as the harness reads them
        from geovideo.codec.source import connectivity, face_walk

        for n, m in ((3, 4), (4, 3), (2, 6)):
            idx = np.arange(n * m).reshape(n, m)
            a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
            faces, _ = connectivity.canonical(np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)]))
            yy, xx = np.divmod(np.arange(n * m), m)
            q = np.stack([3 * xx, 3 * yy], 1)
            sign = connectivity.orientation(q, faces)
            header = bytes([n * m - 3, len(faces) - 1, 1 if sign > 0 else 0])
            seeds.append(folder / f"grid-{n}x{m}")
            seeds[-1].write_bytes(header + q.astype(np.uint8).tobytes() + face_walk.encode(faces, q, sign))
    return seeds


@pytest.mark.parametrize("name", HARNESSES)
def test_the_c_core_is_clean_under_the_sanitizers(name, toolchain):
    tmp, cc, fuzzer = toolchain
    exe = tmp / f"fuzz_{name}"
    sources = [str(FUZZ / f"fuzz_{name}.c"), *(str(C / c) for c in HARNESSES[name])]
    extra = ["-fsanitize=fuzzer"] if fuzzer else [str(FUZZ / "replay.c")]
    build = subprocess.run([cc, *FLAGS, *extra, *sources, "-lm", "-o", str(exe)], capture_output=True, text=True)
    assert build.returncode == 0, build.stderr[-3000:]
    seeds = _seeds(name, tmp / f"seeds-{name}")
    if fuzzer:
        corpus = tmp / f"corpus-{name}"
        corpus.mkdir()
        args = [str(exe), "-max_total_time=20", "-max_len=4096", f"-artifact_prefix={tmp}/", str(corpus),
                str(seeds[0].parent)]  # fmt: skip
    else:
        args = [str(exe), *map(str, seeds), "-random=1500"]
    run = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, (run.stdout + run.stderr)[-4000:]
