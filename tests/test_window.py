"""The glfw window: opens, draws and closes under Xvfb (skipped without Xvfb or glfw); the
keys' effects on the clock and the pipeline, without a window."""

import re
import shutil
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest
from PIL import Image

from geovideo.codec import encode_clip
from geovideo.codec.mesh import synthetic
from geovideo.codec.transform import NumpyTransform
from geovideo.player import window
from geovideo.player.pipeline import PlaybackClock


@pytest.fixture(scope="module")
def gvs(tmp_path_factory):
    path = tmp_path_factory.mktemp("w") / "s.gvs"
    path.write_bytes(encode_clip(synthetic.wobbling_sphere(16, 32, facets=24), gof_size=8, transform=NumpyTransform()))
    return path


def test_a_window_opens_draws_and_closes_under_xvfb(gvs, tmp_path):
    pytest.importorskip("glfw")
    if shutil.which("xvfb-run") is None:
        pytest.skip("no xvfb-run (Debian's xvfb package)")
    shot = tmp_path / "shot.png"
    cmd = ["xvfb-run", "-a", "-s", "-screen 0 640x480x24", sys.executable, "-m", "geovideo.player.cli", "play",
           str(gvs), "--frames", "12", "--screenshot", str(shot), "--width", "160", "--height", "120",
           "--backend", "numpy"]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "showed 12 frames" in done.stderr
    img = np.asarray(Image.open(shot))
    assert img.shape == (120, 160, 3)
    background = np.round(np.array([0.1, 0.1, 0.12]) * 255)
    covered = np.mean(np.abs(img - background).max(axis=2) > 30)
    assert 0.05 < covered < 0.9  # the sphere, in the middle of the background


def test_a_window_plays_a_stream_for_the_clip_time_asked_and_closes(gvs, tmp_path):
    """A stream plays in the window, which closes once it has played --frames frames of clip
    time (each frame due drawn once, or skipped when drawing lags)."""
    pytest.importorskip("glfw")
    if shutil.which("xvfb-run") is None:
        pytest.skip("no xvfb-run (Debian's xvfb package)")
    from geovideo.net.server import BackgroundServer, Server
    from geovideo.net.shaping import Schedule

    with BackgroundServer(Server(gvs.parent, Schedule.constant(4e6))) as url:
        cmd = ["xvfb-run", "-a", "-s", "-screen 0 640x480x24", sys.executable, "-m", "geovideo.player.cli", "play",
               f"{url}/{gvs.name}", "--frames", "24", "--width", "96", "--height", "72",
               "--backend", "numpy"]  # fmt: skip
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    shown = int(re.search(r"showed (\d+) frames", done.stderr).group(1))
    assert 1 <= shown <= 24


class _Pipe:
    def __init__(self, buffered=10):
        self.steps, self.lod, self._buffered, self.asked = ("stitch", "smooth"), 0, buffered, []

    def buffered(self, i):
        return self._buffered

    def set_steps(self, steps):
        self.asked.append(steps)
        self.steps = steps


def test_keys_pause_seek_and_toggle_smoothing():
    h = SimpleNamespace(frames=32, gof_size=8, gof_count=4)
    now = [100.0]
    clock = PlaybackClock(30.0, now=lambda: now[0])
    now[0] += 10 / 30  # frame 10: GOF 1
    state = window._View((0, 0, "z"), "shaded", ("stitch", "smooth"))
    pipe, file_feed = _Pipe(), SimpleNamespace(stream=False)
    state.seek = 2
    window._apply_input(state, clock, pipe, file_feed, h)
    assert clock.frame() == 26
    state.seek = -5
    window._apply_input(state, clock, pipe, file_feed, h)
    assert clock.frame() == 0
    state.toggle_pause = True
    window._apply_input(state, clock, pipe, file_feed, h)
    now[0] += 1.0
    assert clock.paused and clock.frame() == 0
    state.toggle_smooth = True
    window._apply_input(state, clock, pipe, file_feed, h)
    state.toggle_smooth = True
    window._apply_input(state, clock, pipe, file_feed, h)
    assert pipe.asked == [("stitch",), ("stitch", "smooth")]
    # a stream seeks only within what it holds: 2 GOFs from the one on screen
    stream_pipe = _Pipe(buffered=2)
    state.seek = 3
    window._apply_input(state, clock, stream_pipe, SimpleNamespace(stream=True), h)
    assert clock.frame() == 8


def test_the_window_draws_the_source_mesh_and_g_toggles_the_grid(tmp_path):
    pytest.importorskip("glfw")
    if shutil.which("xvfb-run") is None:
        pytest.skip("no xvfb-run (Debian's xvfb package)")
    from geovideo.codec import encode, geometry_video, mesh

    v, f = synthetic.creature(8, 3)
    gv = geometry_video.convert(mesh.Sequence(v, f), 32, cut_rounds=1)
    path = tmp_path / "c.gvs"
    path.write_bytes(encode.encode_clip(gv.frames, vertices=gv.vertices, gof_size=8, transform=NumpyTransform(),
                                      source=encode.Source(gv.connectivity, gv.positions, 12)))  # fmt: skip
    shot = tmp_path / "shot.png"
    cmd = ["xvfb-run", "-a", "-s", "-screen 0 640x480x24", sys.executable, "-m", "geovideo.player.cli", "play",
           str(path), "--frames", "6", "--screenshot", str(shot), "--width", "160", "--height", "120",
           "--up", "z", "--backend", "numpy"]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    img = np.asarray(Image.open(shot)).astype(int)
    background = np.round(np.array([0.1, 0.1, 0.12]) * 255)
    assert 0.05 < np.mean(np.abs(img - background).max(axis=2) > 30) < 0.9
    state = window._View((30.0, 20.0, "z"), "shaded", (), "source", True)
    keys = SimpleNamespace(PRESS=1, REPEAT=2, KEY_ESCAPE=0, KEY_Q=0, KEY_SPACE=-1, KEY_RIGHT=-2, KEY_LEFT=-3,
                           KEY_W=-4, KEY_N=-5, KEY_S=-6, KEY_G=7)  # fmt: skip
    callbacks = {}
    keys.set_key_callback = lambda w, fn: callbacks.setdefault("key", fn)
    for name in ("set_mouse_button_callback", "set_cursor_pos_callback", "set_scroll_callback"):
        setattr(keys, name, lambda w, fn: None)
    window._callbacks(keys, None, state)
    callbacks["key"](None, 7, 0, 1, 0)
    assert state.mesh == "grid" and state.changed
    callbacks["key"](None, 7, 0, 1, 0)
    assert state.mesh == "source"


def test_after_a_late_draw_the_window_draws_the_frame_due_without_waiting():
    """A draw that ends past the next frame's time: the loop goes on to that frame at once,
    where waiting for the frame after it would skip one."""
    target = object.__new__(window.WindowTarget)  # its idle step alone: no window, no GL
    waited = []
    target.glfw = SimpleNamespace(wait_events_timeout=waited.append, set_window_title=lambda *a: None)
    target.h = SimpleNamespace(frames=48, gof_size=16, gof_count=3)
    target.title_at, target.drawn_at = float("inf"), []
    now = [0.0]
    clock = PlaybackClock(30.0, now=lambda: now[0])
    now[0] = 5.2 / 30  # frame 5's draw done before frame 6's time: wait for it
    target.idle(clock, None, 0, 5, None)
    assert waited[-1] == pytest.approx(0.8 / 30)
    now[0] = 6.1 / 30  # frame 5's draw done past frame 6's time: on to frame 6 at once
    target.idle(clock, None, 0, 5, None)
    assert waited[-1] <= 0.001
