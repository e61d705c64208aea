"""Headless playback, from a file and streamed from a local server (skipped without EGL)."""

import time

import numpy as np
import pytest
from PIL import Image

from geovideo.codec import container, encode_clip
from geovideo.codec.mesh import synthetic
from geovideo.codec.transform import NumpyTransform
from geovideo.net.server import BackgroundServer, Server
from geovideo.net.shaping import Schedule


@pytest.fixture(scope="module")
def player():
    try:
        from geovideo.player import play, render

        render.headless_context()
    except Exception as e:  # no moderngl, no EGL, no GL 3.3
        pytest.skip(f"no headless OpenGL: {e}")
    return play


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    root = tmp_path_factory.mktemp("clips")
    clip = synthetic.wobbling_sphere(24, 32, facets=24)
    (root / "c.gvs").write_bytes(encode_clip(clip, gof_size=8, transform=NumpyTransform()))
    return root


def test_play_a_file_writes_every_frame(player, folder, tmp_path):
    stats = player.play(str(folder / "c.gvs"), tmp_path, 30, (), bpv=2.0, transform=NumpyTransform(),
                        width=96, height=64)  # fmt: skip
    files = sorted(tmp_path.glob("frame_*.png"))
    assert stats.frames == 30 and len(files) == 30 and stats.stalls == 0
    assert stats.bpv == pytest.approx(2.0, rel=0.02)
    a, b = (np.asarray(Image.open(files[k]), dtype=float) for k in (0, 12))
    assert a.shape == (64, 96, 3) and np.abs(a - b).mean() > 0.1  # it moves (and loops past frame 24)


@pytest.mark.parametrize("frames, gof", [(20, 8), (1, 16)], ids=["short last GOF", "shorter than a GOF"])
def test_the_bpv_shown_counts_each_gofs_share_of_the_index(player, frames, gof):
    """Every GOF shown once: the bpv of the whole file, however its GOFs divide the frames."""
    data = encode_clip(synthetic.wobbling_sphere(frames, 16), gof_size=gof, transform=NumpyTransform())
    h, gofs = container.parse(data)
    stats = player.PlayStats(shown_bytes={k: g.length for k, g in enumerate(gofs)})
    index = gofs[0].offset
    assert stats.finish(h, index).bpv == pytest.approx(h.bpv(len(data)), rel=1e-9)


def test_play_a_stream_from_a_local_server(player, folder, tmp_path):
    log: list[str] = []
    with BackgroundServer(Server(folder, Schedule.constant(4e6), log=log.append)) as url:
        stats = player.play(url + "/c.gvs", tmp_path, 24, ("stitch",), transform=NumpyTransform(), width=64, height=48)
    assert sum("range=bytes=0-" in line for line in log) == 1  # header and index fetched once
    # real time, and every frame asked for is written (late ones late)
    names = sorted(f.name for f in tmp_path.glob("frame_*.png"))
    assert stats.frames == len(names) == 24 and stats.skipped == 0 and names[-1] == "frame_0023.png"
    assert stats.shown_bytes and all(b > 0 for b in stats.shown_bytes.values()) and np.isfinite(stats.bpv)


def test_skip_late_drops_only_frames_drawing_left_behind(player, folder, tmp_path):
    with BackgroundServer(Server(folder, Schedule.constant(4e6))) as url:
        stats = player.play(url + "/c.gvs", tmp_path, 24, (), transform=NumpyTransform(), width=64, height=48,
                            skip_late=True)  # fmt: skip
    names = sorted(f.name for f in tmp_path.glob("frame_*.png"))
    assert stats.frames == len(names) and stats.frames + stats.skipped == 24


def test_a_stream_plays_the_grid_until_its_connectivity_comes_then_the_source_mesh(
    player, source_clip, tmp_path, monkeypatch
):
    import geovideo.net.client as client

    monkeypatch.setattr(client, "FIRST_REQUEST", 256)  # the block then lies past the first request
    switched = []
    use_source = player.PngTarget.use_source
    monkeypatch.setattr(player.PngTarget, "use_source", lambda t, h, steps: (switched.append((t.mesh, steps)),
                                                                             use_source(t, h, steps)))  # fmt: skip
    (tmp_path / "clips").mkdir()
    (tmp_path / "clips" / "s.gvs").write_bytes(source_clip)
    with BackgroundServer(Server(tmp_path / "clips", Schedule.constant(2e6))) as url:
        stats = player.play(url + "/s.gvs", tmp_path / "out", 48, None, transform=NumpyTransform(), width=64,
                            height=48)  # fmt: skip
        assert switched == [("grid", ("stitch",))]  # from the grid to the source mesh, stitched
    log: list[str] = []
    with BackgroundServer(Server(tmp_path / "clips", Schedule.constant(2e6), log=log.append)) as url:
        stats_grid = player.play(url + "/s.gvs", tmp_path / "grid", 24, None, transform=NumpyTransform(), width=64,
                                 height=48, mesh="grid")  # fmt: skip
    at, n, _ = container.connectivity_span(source_clip)
    starts = [int(line.split("range=bytes=")[1].split("-")[0]) for line in log if "range=bytes=" in line]
    assert stats.frames == 48 and stats.stalls == 0 and len(switched) == 1
    assert stats_grid.frames == 24 and starts and not any(at < s < at + n for s in starts)  # the grid: never fetched


def test_the_rate_from_the_second_frame_leaves_start_up_out(monkeypatch):
    from types import SimpleNamespace

    from geovideo.player import play

    # the first frame 10 s in, the second one draw (0.2 s) past its time, then two more on time
    clock = iter([10.0, 10.7, 11.2, 11.7])
    monkeypatch.setattr(play, "time", SimpleNamespace(monotonic=lambda: next(clock)))
    stats = play.PlayStats()
    rates = []
    for _ in range(4):
        stats.shown(SimpleNamespace(index=0, seconds=0.1, nbytes=1), 0.01)
        rates.append(stats.frames_per_s)
    assert np.isnan(rates[:2]).all() and rates[2:] == pytest.approx([2.0, 2.0])


class _Slow:
    """A target of ``play.run`` that never waits, as the window, whose draws number k take
    ``slow[k]`` seconds (the others none); ``drawn``: the clip frames drawn."""

    waits, mesh, changed = False, "grid", False

    def __init__(self, slow):
        self.slow, self.drawn = slow, []

    def running(self):
        return True

    def poll(self, clock, p, feed):
        pass

    def draw(self, d, j, n, new):
        time.sleep(self.slow.get(len(self.drawn), 0.0))
        self.drawn.append(n)

    def idle(self, clock, p, i, j, d):
        time.sleep(clock.until_next())

    def use_source(self, h, steps):
        pass


def _run_slow(player, folder, slow, frames):
    from geovideo.player.pipeline import DecodePipeline

    feed, target, stats = player.Feed(str(folder / "c.gvs")), _Slow(slow), player.PlayStats()
    with DecodePipeline(feed.header, feed.lengths, NumpyTransform(), ()) as p:
        player.run(feed, p, target, frames, stats)
    return target.drawn, stats


def test_the_clock_starts_once_the_first_picture_is_up(player, folder):
    """A window whose first picture takes long (its uploads) goes on with the next frame, not
    with the frames the clock ran through meanwhile."""
    drawn, stats = _run_slow(player, folder, {0: 0.25}, 4)  # over seven frames of the clip's 30 per second
    assert drawn == list(range(drawn[0], drawn[0] + 4)) and stats.skipped == 0


def test_a_window_counts_the_frames_a_slow_draw_left_behind(player, folder):
    drawn, stats = _run_slow(player, folder, {2: 0.12}, 5)  # three and a half frames' time
    assert stats.skipped == drawn[-1] - drawn[0] - (len(drawn) - 1) >= 2  # every frame the clock passed
