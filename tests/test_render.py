"""Rendering geometry images headless through EGL (skipped where no EGL context can be made)."""

import math

import numpy as np
import pytest

from geovideo.codec import clip, container, encode
from geovideo.codec.mesh import synthetic
from geovideo.codec.transform import NumpyTransform


@pytest.fixture(scope="module")
def renderer():
    try:
        from geovideo.player import render

        ctx = render.headless_context()
    except Exception as e:  # no moderngl, no EGL, no GL 3.3
        pytest.skip(f"no headless OpenGL: {e}")
    r = render.Renderer(ctx, 320, 240)
    yield r
    r.release()


def lat_long_sphere(n: int, radius: float = 1.0) -> np.ndarray:
    theta = np.linspace(0, np.pi, n)[:, None]
    phi = np.linspace(0, 2 * np.pi, n)[None, :]
    xyz = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta) * np.ones_like(phi)], -1)
    return radius * xyz


def test_sphere_silhouette_is_the_analytic_disc(renderer):
    from geovideo.player import render

    r = 0.7
    renderer.upload(lat_long_sphere(256, r))
    for azimuth, elevation in ((30, 20), (-100, 60)):
        cam = render.orbit_camera([-r] * 3, [r] * 3, azimuth, elevation)
        img = renderer.draw(cam, "normals", background=(0, 0, 0))
        covered = int(np.sum(img.max(axis=2) > 20))
        d = np.linalg.norm(cam.eye - cam.target)
        radius_px = math.tan(math.asin(r / d)) / math.tan(math.radians(cam.fov) / 2) * renderer.height / 2
        assert covered == pytest.approx(math.pi * radius_px**2, rel=0.02)


def test_longer_prefixes_render_closer_to_the_full_stream(renderer):
    from geovideo.player import render

    frames = synthetic.wobbling_sphere(8, 64, facets=24)
    data = encode.encode_clip(frames, transform=NumpyTransform())
    header, gofs = container.parse(data[: container.header_length(data)], len(data))
    dec = clip.ClipDecoder(header, NumpyTransform())
    cam = render.orbit_camera(header.bbox_min, header.bbox_max)
    g = gofs[0]

    def shot(nbytes):
        rec, _ = dec.decode_gof(0, data[g.offset : g.offset + nbytes])
        renderer.upload(rec[3])
        return renderer.draw(cam).astype(float)

    full = shot(g.length)
    diffs = [np.abs(shot(int(g.length * f)) - full).mean() for f in (0.01, 0.04, 0.15, 0.5)]
    assert all(a > b for a, b in zip(diffs, diffs[1:])) and diffs[-1] < diffs[0] / 3


def test_modes_and_bad_input(renderer):
    from geovideo.player import render

    grid = lat_long_sphere(32)
    renderer.upload(grid)
    cam = render.orbit_camera([-1] * 3, [1] * 3)
    shaded, wire = renderer.draw(cam, "shaded"), renderer.draw(cam, "wireframe")
    assert shaded.shape == (240, 320, 3) and shaded.dtype == np.uint8
    assert 0 < np.mean(wire.max(axis=2) > 200) < np.mean(shaded.max(axis=2) > 60)  # lines cover less than faces
    with pytest.raises(ValueError, match=r"\(N, N, 3\)"):
        renderer.upload(np.zeros((4, 5, 3)))


def test_render_command(renderer, tmp_path, capsys):
    from PIL import Image

    from geovideo.player.cli import main

    gvs = tmp_path / "s.gvs"
    gvs.write_bytes(encode.encode_clip(synthetic.wobbling_sphere(4, 32), transform=NumpyTransform()))
    png = tmp_path / "f.png"
    assert main(["render", str(gvs), "--frame", "2", "-o", str(png), "--bpv", "4", "--width", "64", "--height", "48",
                 "--backend", "numpy"]) == 0  # fmt: skip
    assert Image.open(png).size == (64, 48)
    with pytest.raises(SystemExit, match="--frame must be in 0..3"):
        main(["render", str(gvs), "--frame", "4", "-o", str(png)])


def test_front_winding_of_closed_open_and_mixed_meshes():
    from geovideo.player import render

    p, f = synthetic.icosphere(2)
    outward = render.front_winding(p, f)
    assert outward in ("ccw", "cw")
    assert render.front_winding(p, f[:, ::-1]) == {"ccw": "cw", "cw": "ccw"}[outward]
    assert render.front_winding(p, f[1:]) is None  # an open edge
    two = np.concatenate([f, f[:, ::-1] + len(p)])  # a second sphere, inside out
    assert render.front_winding(np.concatenate([p, p + 3]), two) is None
    assert render.front_winding(np.concatenate([p, p + 3]), np.concatenate([f, f + len(p)])) == outward
    # a vertex duplicated along a texture seam: welded through twins, the mesh is closed again
    split = f.copy()
    split[0, 0] = len(p)
    twins = np.append(np.arange(len(p)), f[0, 0])
    assert render.front_winding(np.concatenate([p, p[f[0, :1]]]), split) is None
    assert render.front_winding(np.concatenate([p, p[f[0, :1]]]), split, twins) == outward


@pytest.mark.parametrize("flip", [False, True])
def test_culling_the_back_of_a_closed_source_changes_no_pixel_that_counts(renderer, flip):
    from geovideo.player import render

    p, f = synthetic.icosphere(3)
    p = p * np.array([1.0, 0.6, 0.8])  # not a sphere: the far side would shade differently
    f = f[:, ::-1] if flip else f
    cam = render.orbit_camera(p.min(0), p.max(0))
    with renderer.ctx:  # current again: test_render_command made a context of its own
        renderer.upload_source(p, f)
        assert renderer._front is not None
        culled = renderer.draw(cam).astype(int)
        renderer._front = None  # both sides, as for an open mesh
        both = renderer.draw(cam).astype(int)
    assert np.mean(np.any(culled != both, axis=2)) < 0.002
