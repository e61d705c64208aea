"""The player's decode pipeline: the bytes a client holds per GOF -> frames, in the background.

The download side calls :meth:`DecodePipeline.add` with each chunk it receives for a play
index ``i`` (GOF ``i mod n`` of the file: a clip plays in a loop); a worker thread decodes
(3D-SPECK -> inverse DWT -> stitching and smoothing, on the device when the transform is
OpenCL) and keeps the newest decode of each GOF in a store of ``capacity`` GOFs from the
playhead on. A GOF is decoded again when its bytes have grown by ``growth`` (or it is
complete), so the picture sharpens in place; the earliest GOF comes first, since its play
time is nearest. The display side asks :meth:`DecodePipeline.best` for the best decode
ready and never waits for a better one; :class:`PlaybackClock` turns wall time into frames.
The worker runs at a lower priority than the display (``DECODE_NICENESS``, on Linux): a
drawn frame has a deadline, while the decoder works GOFs ahead.

``lod`` > 0 decodes coarser frames (N/2, N/4: ``ClipDecoder.decode_gof``), without the
post-processing, whose side information describes full-size frames. ``set_steps`` switches
the post-processing while playing: what is stored stays on screen until its GOF has been
decoded again with the new steps; ``set_header`` likewise takes a stream's deferred
connectivity block in, and ``set_mesh`` a switch between what is drawn. For the source mesh,
a file with the source connectivity is decoded at its vertices (``ClipDecoder.decode_source``,
the refinement added past the geometry video's bytes), and only those positions are kept:
a GOF's frames are many times their size. For the grid, the geometry video alone is
decoded (the refinement is the source vertices'), post-processed at every rate.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from dataclasses import dataclass

import numpy as np

from geovideo.codec import clip as clipmod
from geovideo.codec import post
from geovideo.codec.container import ClipHeader
from geovideo.codec.errors import FormatError
from geovideo.codec.mesh import split_quads
from geovideo.codec.transform import default_transform

DECODE_NICENESS = 5
"""How much nicer (lower in priority) the decode thread is than the one that made the
pipeline: on a saturated CPU (a software renderer, 2 cores) the frames due on screen come
first, so fewer are late; the decoder, GOFs ahead, catches up while the display waits
(tests/bench/player.py's window runs: skipped frames)."""


def _lower_priority() -> None:
    """This thread ``DECODE_NICENESS`` nicer, where a thread has a nice value of its own (Linux)."""
    if sys.platform != "linux":  # elsewhere PRIO_PROCESS with a thread id names a process
        return
    tid = threading.get_native_id()
    try:
        os.setpriority(os.PRIO_PROCESS, tid, min(19, os.getpriority(os.PRIO_PROCESS, tid) + DECODE_NICENESS))
    except OSError:  # not allowed here: the decoder runs at the display's priority
        pass


@dataclass(frozen=True)
class Decoded:
    index: int  # play index
    nbytes: int  # payload bytes it was decoded from
    frames: np.ndarray | None  # (t, N, N, 3) float32 for the grid; None for the source mesh
    faces: np.ndarray | None  # the GOF's grid index buffer (see DecodePipeline._faces); None if not asked for
    seconds: float  # how long the decode took
    steps: tuple[str, ...] = ()  # the post-processing it went through
    positions: np.ndarray | None = None  # (t, V, 3) float32 at the source vertices for the source mesh, else None
    generation: int = 0  # the header it was decoded with (DecodePipeline.set_header counts them)
    mesh: str = "grid"  # what it was decoded for (DecodePipeline.set_mesh)

    @property
    def count(self) -> int:
        """How many frames it holds."""
        return len(self.positions if self.frames is None else self.frames)


class DecodePipeline:
    def __init__(
        self,
        header: ClipHeader,
        gof_lengths: list[int],
        transform=None,
        steps: tuple[str, ...] = ("stitch", "smooth"),
        capacity: int = 4,
        growth: float = 1.25,
        lod: int = 0,
        mesh: str | None = None,
    ):
        if capacity < 1 or growth <= 1:
            raise ValueError("capacity must be at least 1 and growth above 1")
        if not 0 <= lod <= header.spatial_levels:
            raise ValueError(f"level of detail must be in 0..{header.spatial_levels}")
        self.header, self.lengths, self.capacity, self.growth = header, list(gof_lengths), capacity, growth
        self.lod = lod
        # "source": at the source vertices, no grid index buffer; "grid": the video alone; None: as the header allows
        self.mesh = checked_mesh(mesh) if mesh is not None else "source" if header.connectivity else "grid"
        self.transform = transform or default_transform()
        self.decoder = clipmod.ClipDecoder(header, self.transform)
        self._processors: dict[tuple[str, ...], post.PostProcessor | None] = {}
        self.steps: tuple[str, ...] = ()
        self.post = None
        self._held: dict[int, bytearray] = {}
        self._store: dict[int, Decoded] = {}
        self._playhead = 0
        self._closed = False
        self.decodes = 0  # decodes done, re-decodes included
        self.generation = 0  # headers taken in after the first (set_header)
        self.error: BaseException | None = None
        self._cv = threading.Condition()
        self.set_steps(steps)
        self._thread = threading.Thread(target=self._run, name="geovideo-decode", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------ the download side
    def add(self, i: int, data: bytes) -> None:
        """``data``: the next bytes of play index ``i``'s payload (a ``Session`` sink)."""
        if i < 0 or not data:
            return
        with self._cv:
            held = self._held.setdefault(i, bytearray())
            room = self.lengths[i % len(self.lengths)] - len(held)
            held += data[: max(0, room)]  # never more than the GOF holds
            self._cv.notify()

    def held(self, i: int) -> int:
        with self._cv:
            return len(self._held.get(i, b""))

    def buffered(self, i: int) -> int:
        """How many play indices from ``i`` on hold bytes without a gap."""
        with self._cv:
            n = 0
            while self._held.get(i + n):
                n += 1
            return n

    # ------------------------------------------------------------ the display side
    def set_steps(self, steps: tuple[str, ...]) -> None:
        """Post-process with ``steps`` from now on (none at ``lod`` > 0); the stored GOFs are
        decoded again, and shown as they are until then."""
        steps = tuple(steps) if self.lod == 0 else ()
        if steps not in self._processors:
            self._processors[steps] = post.processor(self.header, steps, self.transform)
        with self._cv:
            self.post = self._processors[steps]
            self.steps = tuple(self.post.active) if self.post is not None else ()
            self._cv.notify()

    def set_mesh(self, mesh: str) -> None:
        """Decode for ``mesh`` ("source" or "grid") from now on; the stored GOFs are decoded
        again, and shown as they are until then."""
        mesh = checked_mesh(mesh)
        with self._cv:
            if mesh != self.mesh:
                self.mesh = mesh
                self._cv.notify()

    def set_header(self, header: ClipHeader, steps: tuple[str, ...]) -> None:
        """Decode with ``header`` from now on (a stream's connectivity block has come) and
        post-process with ``steps``; the stored GOFs are decoded again, shown until then."""
        decoder = clipmod.ClipDecoder(header, self.transform)
        with self._cv:
            self.header, self.decoder = header, decoder
            self._processors.clear()
            self.generation += 1
        self.set_steps(steps)

    def set_playhead(self, i: int) -> None:
        """Play index ``i`` is on screen: what lies behind it is dropped."""
        with self._cv:
            self._playhead = i
            for j in [j for j in self._store if j < i]:
                del self._store[j]
            for j in [j for j in self._held if j < i]:
                del self._held[j]
            self._cv.notify()

    def best(self, i: int) -> Decoded | None:
        """The newest decode of play index ``i``, or None if there is none yet."""
        with self._cv:
            return self._store.get(i)

    def wait_for(self, i: int, nbytes: int = 1, timeout: float = 10.0) -> Decoded | None:
        """Block until play index ``i`` is decoded from at least ``nbytes`` (for tests and
        headless playback, which may wait; the window never does)."""
        end = time.monotonic() + timeout
        with self._cv:
            while True:
                d = self._store.get(i)
                if d is not None and d.nbytes >= min(nbytes, len(self._held.get(i, b""))):
                    return d
                if isinstance(self.error, FormatError):  # a malformed stream: the one documented error
                    raise self.error
                if self.error is not None:
                    raise RuntimeError("the decode thread failed") from self.error
                left = end - time.monotonic()
                if left <= 0:
                    return d
                self._cv.wait(left)

    def close(self) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify_all()
        self._thread.join(timeout=30)

    def __enter__(self) -> DecodePipeline:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------ the worker
    def _job(self) -> tuple | None:
        """The next GOF to decode: within the store's window, not decoded yet or grown by
        ``growth`` (or complete) since; the earliest first."""
        for i in range(self._playhead, self._playhead + self.capacity):
            held = self._held.get(i)
            if not held:
                continue
            done = self._store.get(i)
            complete = len(held) >= self.lengths[i % len(self.lengths)]
            if (
                done is None
                or done.steps != self.steps
                or done.generation != self.generation
                or done.mesh != self.mesh
                or len(held) >= self.growth * done.nbytes
                or (complete and len(held) > done.nbytes)
            ):
                return i, bytes(held), self.post, self.steps, self.decoder, self.generation, self.mesh
        return None

    @staticmethod
    def _faces(frames: np.ndarray, proc) -> np.ndarray:
        """The GOF's index buffer: the stretch-adaptive triangulation when asked for, else the
        shorter-diagonal split of its middle frame (once per GOF, not per frame: the split costs
        time, and the renderer then uploads only each frame's texture)."""
        if proc is not None and "triangulate" in proc.active:
            return proc.faces(frames).astype(np.uint32)
        return split_quads(frames[len(frames) // 2]).astype(np.uint32)  # what the renderer uploads

    def _run(self) -> None:
        _lower_priority()
        try:
            while True:
                with self._cv:
                    job = self._job()
                    while job is None and not self._closed:
                        self._cv.wait()
                        job = self._job()
                    if self._closed:
                        return
                i, data, proc, steps, decoder, generation, mesh = job
                t0 = time.perf_counter()
                k = i % len(self.lengths)
                frames = faces = positions = None
                if mesh == "source" and decoder.header.connectivity:
                    positions = decoder.decode_source(k, data, proc, self.lod, keep_frames=False)[0]
                else:  # the grid, or a source not yet known (a stream's deferred connectivity block)
                    frames, _ = decoder.decode_gof(k, data, proc, self.lod)
                    faces = self._faces(frames, proc)
                d = Decoded(i, len(data), frames, faces, time.perf_counter() - t0, steps, positions, generation, mesh)
                with self._cv:
                    if i >= self._playhead:
                        self._store[i] = d
                    self.decodes += 1
                    self._cv.notify_all()
        except BaseException as e:  # surfaced to the display side by wait_for
            with self._cv:
                self.error = e
                self._cv.notify_all()


MESHES = ("source", "grid")


def checked_mesh(mesh: str) -> str:
    """``mesh`` if it is one of ``MESHES``, else ``ValueError``."""
    if mesh not in MESHES:
        raise ValueError(f"mesh must be source or grid, not {mesh!r}")
    return mesh


class PlaybackClock:
    """Frames of a clip at its frame rate from wall time, with pause and seek. ``stall``
    holds the clock while nothing at all can be shown."""

    def __init__(self, frame_rate: float, now=time.monotonic):
        self.rate, self._now = frame_rate, now
        self._origin, self._paused_at = now(), None
        self.seeks = 0  # how many times it was set to a frame (a jump that is not a frame skipped)

    def frame(self) -> int:
        t = self._paused_at if self._paused_at is not None else self._now()
        return int((t - self._origin) * self.rate + 1e-6)  # a frame due now is not one short by rounding

    @property
    def paused(self) -> bool:
        return self._paused_at is not None

    def pause(self) -> None:
        if self._paused_at is None:
            self._paused_at = self._now()

    def resume(self) -> None:
        if self._paused_at is not None:
            self._origin += self._now() - self._paused_at
            self._paused_at = None

    def seek(self, frame: int) -> None:
        """Continue from ``frame`` (0 or later)."""
        t = self._paused_at if self._paused_at is not None else self._now()
        self._origin = t - max(0, frame) / self.rate
        self.seeks += 1

    def until_next(self) -> float:
        """Seconds until the next frame is due (a long time while paused)."""
        if self._paused_at is not None:
            return 1.0
        t = (self._now() - self._origin) * self.rate
        return (int(t) + 1 - t) / self.rate

    def stall(self, seconds: float) -> None:
        """Shift the clock back by ``seconds`` spent waiting."""
        self._origin += seconds


def locate(header: ClipHeader, frame: int) -> tuple[int, int]:
    """(play index, frame within the GOF) of clip frame ``frame``, the clip played in a loop."""
    loop, f = divmod(frame, header.frames)
    k = f // header.gof_size
    return loop * header.gof_count + k, f - k * header.gof_size


def first_frame(header: ClipHeader, i: int) -> int:
    """The clip frame (counted over the loops) at which play index ``i`` starts."""
    loop, k = divmod(i, header.gof_count)
    return loop * header.frames + k * header.gof_size
