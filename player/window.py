"""The player's window: glfw + moderngl, the decode pipeline behind it, never waiting: a
target of the one playback loop (``play.run``), as the headless PNG writer is.

Each pass of the loop reads the playback clock, shows the best decode ready for that frame
(re-drawn only when the frame, its decode, the camera or the mode changed: on a CPU
renderer a draw costs as much as decoding) and otherwise waits for input until the next
frame is due. A GOF with nothing decoded yet is a stall: the last picture stays and the
clock holds.

Keys: space pause, left/right seek one GOF, W wireframe, S smoothing on/off, N normal
colours, Q or Esc quit. Mouse: drag to orbit, wheel to zoom. The title shows frames drawn
per second, the bpv of the GOF on screen and the seconds of video buffered.

A stream keeps downloading on its own real-time clock (``net.session``): pausing does not
pause it, and seeking is limited to what it has already brought (nothing behind the
playhead is kept).
"""

from __future__ import annotations

import sys
import time

from geovideo.codec import post

from . import play, render
from .pipeline import DecodePipeline, PlaybackClock, first_frame, locate
from .play import Feed, PlayStats, default_steps, pick_mesh

HELP = (
    "keys: space pause, left/right seek a GOF, W wireframe, S smoothing, N normals, G source mesh / grid, Q quit; "
    "drag orbits, wheel zooms"
)


class DisplayError(RuntimeError):
    """No window can be opened (no display, no glfw, no OpenGL 3.3)."""


def open_window(width: int, height: int, title: str, visible: bool = True):
    """A glfw window with a current OpenGL 3.3 core context, and its moderngl context."""
    try:
        import glfw
    except ImportError:
        raise DisplayError("the window needs the glfw package (pip install glfw)") from None
    import warnings

    import moderngl

    with warnings.catch_warnings(record=True) as said:  # glfw reports its errors as warnings
        warnings.simplefilter("always")
        ok = glfw.init()
    if not ok:
        why = "; ".join(str(w.message) for w in said) or "glfw.init failed"
        raise DisplayError(f"no display for a window ({why}); set DISPLAY, or play with --headless")
    glfw.window_hint(glfw.CONTEXT_VERSION_MAJOR, 3)
    glfw.window_hint(glfw.CONTEXT_VERSION_MINOR, 3)
    glfw.window_hint(glfw.OPENGL_PROFILE, glfw.OPENGL_CORE_PROFILE)
    glfw.window_hint(glfw.OPENGL_FORWARD_COMPAT, True)
    glfw.window_hint(glfw.VISIBLE, visible)
    win = glfw.create_window(width, height, title, None, None)
    if not win:
        glfw.terminate()
        raise DisplayError("glfw could not open an OpenGL 3.3 core window")
    glfw.make_context_current(win)
    glfw.swap_interval(1)
    return glfw, win, moderngl.create_context(require=330)


def can_open() -> bool:
    """Whether a window could be opened here (a display and glfw), without opening one."""
    try:
        import glfw
    except ImportError:
        return False
    import os

    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return False
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ok = glfw.init()
    if ok:
        glfw.terminate()
    return bool(ok)


class _View:
    """The interactive state: camera angles and zoom, mode, pause; set by the callbacks."""

    def __init__(self, view, mode, steps, mesh="grid", can_toggle_mesh=False):
        self.azimuth, self.elevation, self.up = view
        self.mesh, self.can_toggle_mesh = mesh, can_toggle_mesh
        self.steps = tuple(steps)  # as asked for (S toggles smoothing in it)
        self.zoom, self.mode, self.base_mode = 1.0, mode, mode
        self.dragging, self.last = False, (0.0, 0.0)
        self.seek, self.toggle_smooth, self.toggle_pause = 0, False, False
        self.changed = True

    def camera(self, h):
        zoomed = 1.1 * self.zoom
        return render.orbit_camera(h.bbox_min, h.bbox_max, self.azimuth, self.elevation, self.up, margin=zoomed)


class WindowTarget:
    """The window as the playback loop's target (``play.run``): never waiting, input polled
    each pass, the frame on screen drawn again when the view changed."""

    waits = False

    def __init__(self, glfw, win, ctx, h, name: str, state: _View, screenshot=None):
        self.glfw, self.win, self.ctx, self.h, self.name, self.state = glfw, win, ctx, h, name, state
        self.renderer = render.Renderer(ctx, 16, 16)  # its offscreen target is not used here
        self.screenshot, self.last = screenshot, None
        self.title_at, self.drawn_at = 0.0, []

    @property
    def mesh(self) -> str:
        return self.state.mesh

    @property
    def changed(self) -> bool:
        return self.state.changed

    @changed.setter
    def changed(self, value: bool) -> None:
        self.state.changed = value

    def running(self) -> bool:
        return not self.glfw.window_should_close(self.win)

    def poll(self, clock: PlaybackClock, p: DecodePipeline, feed: Feed) -> None:
        _apply_input(self.state, clock, p, feed, self.h)
        p.set_mesh(self.state.mesh)  # G: the stored GOFs are decoded again for the other mesh

    def draw(self, d, j: int, n: int, new: bool) -> None:
        if new:
            self.renderer.show(d, j, self.h.source)
            self.drawn_at.append(time.monotonic())
        fw, fh = self.glfw.get_framebuffer_size(self.win)
        self.ctx.screen.viewport = (0, 0, max(1, fw), max(1, fh))
        self.renderer.render(self.ctx.screen, self.state.camera(self.h), self.state.mode)
        if self.screenshot is not None:
            self.ctx.finish()
            self.last = render.read_pixels(self.ctx.screen)
        self.glfw.swap_buffers(self.win)

    def use_source(self, h, steps) -> None:
        self.h = h
        self.state.mesh, self.state.steps, self.state.can_toggle_mesh = "source", tuple(steps), True
        self.state.changed = True

    def idle(self, clock: PlaybackClock, p: DecodePipeline, i: int, j: int, d) -> None:
        now = time.monotonic()
        if now - self.title_at > 0.5:
            self.drawn_at = [t for t in self.drawn_at if t > now - 2.0]
            self.glfw.set_window_title(self.win, _title(self.name, self.h, p, i, j, d, self.drawn_at, clock))
            self.title_at = now
        behind = locate(self.h, clock.frame()) != (i, j)  # the next frame is due already: no wait for the one after
        self.glfw.wait_events_timeout(0.001 if behind else max(0.001, min(0.05, clock.until_next())))


def run(
    source: str,
    frames: int = 0,
    steps: tuple[str, ...] | None = None,
    bpv: float | None = None,
    transform=None,
    width: int = 960,
    height: int = 720,
    mode: str = "shaded",
    view: tuple[float, float, str] = (30.0, 20.0, "z"),
    progress=None,
    lod: int = 0,
    screenshot=None,
    seconds: float = 3600.0,
    mesh: str | None = None,
) -> PlayStats:
    """Play ``source`` in a window until it is closed, or ``frames`` frames were drawn from a
    file (0: no limit), or a stream has played ``frames`` frames of clip time (0: ``seconds``),
    as headless playback counts them: drawing slower than the clip skips frames, and the
    stream brings only what was asked for; ``screenshot``: a PNG path for the last picture."""
    feed = Feed(source, bpv, mesh)
    h = feed.header
    turn = play.source_steps(mesh, steps, lod)
    mesh = pick_mesh(h, mesh, drawing=True)
    steps = default_steps(mesh, lod) if steps is None else steps
    name = source.rsplit("/", 1)[-1]
    glfw, win, ctx = open_window(width, height, f"geovideo - {name}")
    state = _View(view, mode, steps, mesh, bool(h.connectivity) and h.chart_labels is None)
    _callbacks(glfw, win, state)
    target = WindowTarget(glfw, win, ctx, h, name, state, screenshot)
    stats = PlayStats()
    if progress:
        progress(HELP)
    if feed.stream and frames:
        seconds = frames / h.frame_rate
    try:
        with DecodePipeline(h, feed.lengths, transform, steps, lod=lod, mesh=mesh) as p:
            feed.start(p, seconds + 1.0)
            play.run(feed, p, target, frames, stats, seconds, source_steps=turn)
            feed.stop()
        if screenshot is not None and target.last is not None:
            render.save_png(screenshot, target.last)
    finally:
        target.renderer.release()
        glfw.destroy_window(win)
        glfw.terminate()
    return stats.finish(h, feed.index_bytes)


def _title(name, h, p, i, j, d, drawn_at, clock) -> str:
    fps = (len(drawn_at) - 1) / (drawn_at[-1] - drawn_at[0]) if len(drawn_at) > 1 else 0.0
    bpv = h.bpv(d.nbytes, h.gof_frames(i % h.gof_count)) if d is not None else 0.0
    ahead = p.buffered(i)
    buffered = sum(h.gof_frames(k % h.gof_count) for k in range(i, i + ahead)) - j if ahead else 0
    paused = " - paused" if clock.paused else ""
    return f"geovideo - {name} - {fps:4.1f} fps, {bpv:5.2f} bpv, {buffered / h.frame_rate:4.1f} s buffered{paused}"


def _callbacks(glfw, win, state: _View) -> None:
    def key(_w, k, _scancode, action, _mods):
        if action not in (glfw.PRESS, glfw.REPEAT):
            return
        if k in (glfw.KEY_ESCAPE, glfw.KEY_Q):
            glfw.set_window_should_close(win, True)
        elif k == glfw.KEY_SPACE:
            state.toggle_pause = True
        elif k == glfw.KEY_RIGHT:
            state.seek += 1
        elif k == glfw.KEY_LEFT:
            state.seek -= 1
        elif k == glfw.KEY_W:
            state.mode = state.base_mode if state.mode == "wireframe" else "wireframe"
        elif k == glfw.KEY_N:
            state.mode = state.base_mode if state.mode == "normals" else "normals"
        elif k == glfw.KEY_S:
            state.toggle_smooth = True
        elif k == glfw.KEY_G and state.can_toggle_mesh:
            state.mesh = "grid" if state.mesh == "source" else "source"
        state.changed = True

    def button(_w, b, action, _mods):
        if b == glfw.MOUSE_BUTTON_LEFT:
            state.dragging = action == glfw.PRESS
            state.last = glfw.get_cursor_pos(win)

    def cursor(_w, x, y):
        if state.dragging:
            lx, ly = state.last
            state.azimuth -= 0.4 * (x - lx)
            state.elevation = max(-89.0, min(89.0, state.elevation + 0.4 * (y - ly)))
            state.last, state.changed = (x, y), True

    def scroll(_w, _dx, dy):
        state.zoom = max(0.2, min(5.0, state.zoom * 0.9**dy))
        state.changed = True

    glfw.set_key_callback(win, key)
    glfw.set_mouse_button_callback(win, button)
    glfw.set_cursor_pos_callback(win, cursor)
    glfw.set_scroll_callback(win, scroll)


def _apply_input(state: _View, clock: PlaybackClock, p: DecodePipeline, feed: Feed, h) -> None:
    if state.toggle_pause:
        clock.resume() if clock.paused else clock.pause()
        state.toggle_pause = False
    if state.seek:
        n = clock.frame()
        i, _ = locate(h, n)
        target = max(0, n + state.seek * h.gof_size)
        if feed.stream:  # only within what the stream holds, from the GOF on screen on
            last = i + max(0, p.buffered(i) - 1)
            target = max(min(target, first_frame(h, last)), first_frame(h, i))
        clock.seek(target)
        state.seek = 0
    if state.toggle_smooth:
        on = "smooth" not in state.steps
        state.steps = tuple(s for s in post.STEPS if (s in state.steps and s != "smooth") or (s == "smooth" and on))
        p.set_steps(state.steps)
        if p.lod:
            print("geovideo: post-processing works at full resolution only (--lod 0)", file=sys.stderr)
        elif on and "smooth" not in p.steps:
            print("geovideo: this clip has no side information for smoothing", file=sys.stderr)
        state.toggle_smooth = False
