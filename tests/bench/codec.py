"""Codec benchmark on a synthetic smooth GOF: DWT and SPECK speed, rate-distortion, and the
gain of the arithmetic coder over the same decisions written as raw bits.

    python tests/bench/codec.py [--size 512] [--frames 16] [--repeat 5]

Units: times are medians over --repeat runs, in ms; a sample is one coordinate of one pixel
(3 x frames x size^2 per GOF); PSNR = 20 log10(peak / RMSE) with peak the largest extent of
the GOF's bounding box. The SPECK sections run on two GOFs: the smooth synthetic sphere, and
the same surface sampled from a 96 x 96-vertex mesh (the creases of a real geometry video).
This machine's speed drifts by +-25% over minutes: compare figures of one run only.

Targets (issue 2, on 2 cores): inverse DWT on OpenCL <= 150 ms and >= 5x numpy; SPECK
decode of a 256 KB prefix <= 60 ms; SPECK + inverse DWT >= 60 frames/s at 256 KB per GOF;
full SPECK encode >= 15 frames/s; arithmetic-coded >= 10% smaller than raw bits at equal
PSNR.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import common  # tests/bench/common.py, beside this script
import numpy as np

from geovideo.codec import cl as codec_cl
from geovideo.codec import speck
from geovideo.codec.encode import DEFAULT_PLANES
from geovideo.codec.mesh import synthetic
from geovideo.codec.transform import NumpyTransform, dwt

RD_PLANES = 28


def median_ms(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(1000 * (time.perf_counter() - t0))
    return statistics.median(times)


def psnr(rec: np.ndarray, ref: np.ndarray, peak: float) -> float:
    mse = float(np.mean((rec.astype(np.float64) - ref) ** 2))
    return math.inf if mse == 0 else 20 * math.log10(peak / math.sqrt(mse))


def smallest_prefix_with_error(data: bytes, shape, raw: bool, target: float, coeffs: np.ndarray) -> int:
    """Bisection: the shortest prefix of ``data`` whose coefficient error is <= ``target``."""
    lo, hi, out = 0, len(data), np.empty(shape, np.float32)
    while lo < hi:
        mid = (lo + hi) // 2
        speck.decode(data[:mid], *shape[1:], out=out, raw=raw)
        if float(np.sum((out.astype(np.float64) - coeffs) ** 2)) <= target:
            hi = mid
        else:
            lo = mid + 1
    return lo


def speck_section(name: str, gof: np.ndarray, plan: dwt.Plan, transform, peak: float, repeat: int) -> None:
    """SPECK encode and decode speed, rate-distortion and the coder's gain on one GOF."""
    T, N, samples = plan.frames, plan.height, gof.size
    coeffs = transform.forward(gof, plan)
    step = 2.0 ** (math.floor(math.log2(float(np.abs(coeffs).max()))) + 1 - DEFAULT_PLANES)
    x = coeffs / np.float32(step)
    enc_ms = median_ms(lambda: speck.encode(x), repeat)
    data, points = speck.encode(x)
    raw, _ = speck.encode(x, raw=True)
    print(f"\n=== {name} GOF: full stream {len(data)} bytes ({8 * len(data) / samples:.3f} bits/sample), "
          f"{len(points)} bit-planes")  # fmt: skip
    print(f"SPECK encode of the full stream: {enc_ms:.1f} ms = {T / (enc_ms / 1000):.1f} frames/s, "
          f"{samples / enc_ms / 1000:.1f} Msamples/s")  # fmt: skip

    out, scratch = np.empty_like(x), speck.scratch_for(T, N, N)
    print("SPECK decode (ms, median; reused output and scratch, as ClipDecoder does)")
    head = ("prefix bytes", "ms", "Msamples/s", "MB/s", "+ inverse DWT", "frames/s")
    print("  " + " ".join(f"{h:>{w}s}" for h, w in zip(head, (12, 8, 11, 8, 14, 9))))
    for nbytes in sorted({16 << 10, 64 << 10, 256 << 10, 1 << 20, len(data)}):
        if nbytes > len(data):
            continue
        prefix = data[:nbytes]
        ms = median_ms(lambda prefix=prefix: speck.decode(prefix, T, N, N, out=out, scratch=scratch), repeat)

        def whole(prefix=prefix):
            c, _ = speck.decode(prefix, T, N, N, out=out, scratch=scratch)
            transform.inverse(c, plan, scale=step)

        whole_ms = median_ms(whole, repeat)
        print(f"  {nbytes:12d} {ms:8.1f} {samples / ms / 1000:11.1f} {nbytes / ms / 1000:8.2f} "
              f"{whole_ms:14.1f} {T / (whole_ms / 1000):9.1f}")  # fmt: skip

    # The default 20 planes stop short of 0.5 bits/sample on smooth data: code 28 for this table.
    step = 2.0 ** (math.floor(math.log2(float(np.abs(coeffs).max()))) + 1 - RD_PLANES)
    x = coeffs / np.float32(step)
    data, _ = speck.encode(x)
    raw, _ = speck.encode(x, raw=True)
    print(f"Rate-distortion with {RD_PLANES} bit-planes (PSNR in dB) and the raw bits the same decisions need")
    print(f"  {'bits/sample':>11s} {'bytes':>9s} {'PSNR':>7s} {'raw bytes':>10s} {'AC / raw':>9s}")
    for rate in (0.01, 0.05, 0.1, 0.5, 1.0):
        nbytes = int(rate * samples / 8)
        if nbytes > len(data):
            print(f"  {rate:11.2f} beyond the full stream ({len(data)} bytes)")
            continue
        c, _ = speck.decode(data[:nbytes], T, N, N, out=out)
        err = float(np.sum((c.astype(np.float64) - x) ** 2))
        rec = transform.inverse(c, plan, scale=step)
        need = smallest_prefix_with_error(raw, x.shape, True, err, x)
        print(f"  {rate:11.2f} {nbytes:9d} {psnr(rec, gof, peak):7.2f} {need:10d} {nbytes / need:9.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--frames", type=int, default=16)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--facets", type=int, default=96, help="the synthetic surface's mesh resolution (creases)")
    ap.add_argument("--numpy-repeat", type=int, default=3, help="runs of the (slow) numpy transform")
    args = ap.parse_args()

    T, N = args.frames, args.size
    frames = synthetic.wobbling_sphere(T, N, facets=args.facets)
    gof = np.ascontiguousarray(np.moveaxis(frames - frames.mean(axis=(0, 1, 2)), 3, 0))
    plan = dwt.Plan.for_shape(T, N, N)
    samples = gof.size
    peak = float(np.max(np.ptp(frames.reshape(-1, 3), axis=0)))
    print(f"GOF 3 x {T} x {N} x {N} = {samples / 1e6:.2f} M samples, {plan.spatial_levels} spatial / "
          f"{plan.temporal_levels} temporal levels")  # fmt: skip

    # --- 3D DWT
    ref = NumpyTransform()
    coeffs = ref.forward(gof, plan)
    rows = [("numpy, Haar along time", median_ms(lambda: ref.forward(gof, plan), args.numpy_repeat),
             median_ms(lambda: ref.inverse(coeffs, plan), args.numpy_repeat))]  # fmt: skip
    # the encoder's default along time: a KLT (its cost does not depend on the basis, here a random rotation)
    basis = np.linalg.qr(np.random.default_rng(0).standard_normal((T, T)))[0].astype(np.float32).tobytes()
    klt = dwt.Plan.for_shape(T, N, N, temporal_filter="klt", temporal_basis=basis)
    rows.append(("numpy, KLT along time", median_ms(lambda: ref.forward(gof, klt), args.numpy_repeat),
                 median_ms(lambda: ref.inverse(coeffs, klt), args.numpy_repeat)))  # fmt: skip
    reference = median_ms(lambda: dwt.inverse(coeffs, plan, reference=True), args.numpy_repeat)
    try:
        import pyopencl as cl

        from geovideo.codec.transform.dwt_cl import OpenCLTransform

        ocl = OpenCLTransform()
        ocl.inverse(coeffs, plan)  # build and warm
        a, b = ocl.buffers(plan)

        def kernels_only():
            ocl.enqueue_inverse(a, b, plan)
            ocl.queue.finish()

        cl.enqueue_copy(ocl.queue, a, coeffs)
        rows.append((f"OpenCL ({ocl.device.name.strip()})", median_ms(lambda: ocl.forward(gof, plan), args.repeat),
                     median_ms(lambda: ocl.inverse(coeffs, plan), args.repeat)))  # fmt: skip
        inv_kernels = median_ms(kernels_only, args.repeat)
    except Exception as e:  # no OpenCL: report the reference only (in one line where it compiles nothing)
        print(f"OpenCL unavailable: {codec_cl.unusable() or e}")
        ocl, inv_kernels = None, None
    print("\n3D DWT per GOF (ms, median; OpenCL figures include host<->device copies)")
    print(f"  {'backend':44s} {'forward':>9s} {'inverse':>9s}")
    for name, f, i in rows:
        print(f"  {name:44s} {f:9.1f} {i:9.1f}")
    print(f"  numpy inverse (Haar) with its spatial levels in C: {rows[0][2]:.1f} ms; with the numpy reference's "
          f"{reference:.1f} ms ({reference / rows[0][2]:.1f}x)")  # fmt: skip
    if ocl is not None:
        print(f"  OpenCL inverse, kernels only: {inv_kernels:.1f} ms; speed-up of inverse over numpy: "
              f"{rows[0][2] / rows[-1][2]:.1f}x (with copies), {rows[0][2] / inv_kernels:.1f}x (kernels)")  # fmt: skip
    transform = ocl or ref

    for name, facets in (("smooth", None), (f"faceted ({args.facets}x{args.facets} mesh)", args.facets)):
        clip = synthetic.wobbling_sphere(T, N, facets=facets)
        gof = np.ascontiguousarray(np.moveaxis(clip - clip.mean(axis=(0, 1, 2)), 3, 0))
        peak = float(np.max(np.ptp(clip.reshape(-1, 3), axis=0)))
        speck_section(name, gof, plan, transform, peak, args.repeat)

    # --- GOF size: compression against latency
    print("\nGOF size against compression (64 frames of 128x128, 48x48 facets, 0.1 bits/sample, numpy)")
    print(f"  {'GOF':>4s} {'PSNR':>7s} {'latency ms at 30 fps':>21s}")
    clip = synthetic.wobbling_sphere(64, 128, facets=48)
    from geovideo.codec import container
    from geovideo.codec.clip import ClipDecoder
    from geovideo.codec.encode import encode_clip

    for g in (1, 4, 8, 16, 32, 64):
        blob = encode_clip(clip, gof_size=g, transform=ref)
        header, gofs = container.parse(blob, len(blob))
        dec = ClipDecoder(header, ref)
        budget = 0.1 * 3 * 128 * 128 / 8
        recs = [dec.decode_gof(k, blob[e.offset : e.offset + int(budget * e.frames)])[0] for k, e in enumerate(gofs)]
        p = psnr(np.concatenate(recs), clip, float(np.max(np.ptp(clip.reshape(-1, 3), axis=0))))
        print(f"  {g:4d} {p:7.2f} {1000 * g / 30:21.0f}")


if __name__ == "__main__":
    raise SystemExit(common.run(main, "codec"))
