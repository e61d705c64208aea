"""Benchmark: rendering geometry images headless (EGL; llvmpipe on a machine without a GPU).

For grids of 512^2, 256^2 and 128^2 (the faceted synthetic sphere, every grid vertex in
view), an 800 x 600 frame: draw only (the frame already on the
GPU), and upload + draw (texture, shorter-diagonal index buffer computed per frame, draw,
read back). Medians of 15 after 3 warm-up frames.

    python tests/bench/render.py
"""

from __future__ import annotations

import common
import numpy as np
from common import median_s  # tests/bench/common.py, beside this script

from geovideo.codec.mesh import synthetic
from geovideo.player import render


def median_ms(fn, repeat: int = 15, warmup: int = 3) -> float:
    return 1000 * median_s(fn, repeat, warmup)


def main() -> int:
    ctx = render.headless_context()
    print(f"renderer: {ctx.info['GL_RENDERER']}, 800 x 600")
    r = render.Renderer(ctx, 800, 600)
    base = synthetic.wobbling_sphere(1, 512, facets=96)[0]
    for n in (512, 256, 128):
        grid = base[:: 512 // n, :: 512 // n] if n < 512 else base
        grid = np.ascontiguousarray(grid)
        flat = grid.reshape(-1, 3)
        cam = render.orbit_camera(flat.min(0), flat.max(0))
        r.upload(grid)
        draw = median_ms(lambda cam=cam: r.draw(cam))
        both = median_ms(lambda grid=grid, cam=cam: (r.upload(grid), r.draw(cam)))
        print(f"  {n}x{n}: draw {draw:6.1f} ms ({1000 / draw:5.1f} frames/s), upload + draw {both:6.1f} ms "
              f"({1000 / both:5.1f} frames/s)")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(common.run(main, "render"))
