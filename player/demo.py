"""``geovideo demo``: the whole chain on the built-in synthetic animation.

The galloping creature with its eyes and a spinning ring (``codec.synthetic``: four parts,
one with a handle) -> a multi-chart geometry video -> encode (with a boundary map per chart, the
creature's own connectivity, the chart layout and the refinement)
-> served on 127.0.0.1 through a bandwidth trace that drops and recovers -> played as it
streams (a window where a display exists, PNG frames otherwise), as the creature's own mesh
-> a summary: frames shown, the bpv of each GOF as shown, stalls, and the surface error of
what was shown next to the remeshing error (the uncompressed geometry video's).

The trace is set in bpv of this clip (bits per second = bpv x vertices x frame rate), so
the drop is the same whatever the mesh: ``HIGH_BPV`` for the first third, ``LOW_BPV`` for
the second, ``HIGH_BPV`` again.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from geovideo.codec import clip as clipmod
from geovideo.codec import container, decode, geometry_video, mesh, post
from geovideo.codec import encode as encodemod
from geovideo.codec.container import GvsFile
from geovideo.codec.eval import metrics
from geovideo.codec.mesh import synthetic
from geovideo.codec.transform import default_transform

HIGH_BPV, LOW_BPV = 6.0, 0.4


@dataclass
class Options:
    frames: int = 32  # of the synthetic creature
    subdivisions: int = 5  # of its body's icosphere: 10242 vertices, and 724 in its eyes and ring
    size: int = 128  # geometry image N
    cut_rounds: int = 6
    seconds: float = 9.0  # played
    out: Path | None = None  # PNG folder when headless
    window: bool = True  # a window if a display exists
    width: int = 640
    height: int = 480
    mode: str = "shaded"
    view: tuple[float, float, str] = (30.0, 20.0, "z")  # azimuth, elevation, up axis
    samples: int = 20_000  # surface samples per frame and side for the RMS
    transform: object = None


def run(opt: Options, say) -> dict:
    """Run the demo, reporting through ``say``; returns the summary's figures."""
    from geovideo.net.server import BackgroundServer, Server
    from geovideo.net.shaping import Schedule

    from . import play, window

    v, f = synthetic.multi_part_creature(opt.frames, opt.subdivisions)
    seq = mesh.Sequence(v, f)
    nv = v.shape[1]
    say(f"synthetic creature: {seq.frames} frames of {nv} vertices in 4 parts (a body, two eyes, a ring)")
    gv = geometry_video.convert(seq, opt.size, cut_rounds=opt.cut_rounds,
                                progress=lambda m: say(m) if "L-BFGS" not in m else None)  # fmt: skip
    transform = opt.transform or default_transform()
    side = post.side_info(gv.frames, gv.features, tiles=gv.connectivity.charts)
    data = encodemod.encode_clip(gv.frames, vertices=nv, transform=transform, side=side,
                               source=encodemod.Source(gv.connectivity, gv.positions), origin=gv.origin)  # fmt: skip
    bpv = container.bits_per_vertex(len(data), nv, seq.frames)
    say(f"geometry video {opt.size}x{opt.size}; encoded {len(data)} bytes ({bpv:.2f} bpv), {transform.name} transform")

    fps = 30.0
    third = opt.seconds / 3
    rates = [b * nv * fps for b in (HIGH_BPV, LOW_BPV, HIGH_BPV)]
    schedule = Schedule((0.0, third, 2 * third), tuple(rates))
    use_window = opt.window and window.can_open()
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "creature.gvs").write_bytes(data)
        gvs = GvsFile(Path(tmp) / "creature.gvs")
        say(f"serving on 127.0.0.1 through a trace: {rates[0] / 1e6:.2f} Mbit/s ({HIGH_BPV:g} bpv), from "
            f"{third:.0f} s {rates[1] / 1e6:.2f} Mbit/s ({LOW_BPV:g} bpv), from {2 * third:.0f} s back up")  # fmt: skip
        steps = None  # the player's default for the source mesh
        frames = int(opt.seconds * fps)
        t0 = time.perf_counter()
        with BackgroundServer(Server(tmp, schedule)) as url:
            if use_window:
                say("playing in a window (" + window.HELP + ")")
                stats = window.run(url + "/creature.gvs", frames=0, steps=steps, transform=transform,
                                   width=opt.width, height=opt.height, mode=opt.mode, view=opt.view,
                                   seconds=opt.seconds)  # fmt: skip
            else:
                out = opt.out or Path("demo-frames")
                say(f"no display: playing headless into {out}/")
                stats = play.play(url + "/creature.gvs", out, frames, steps, transform=transform,
                                  width=opt.width, height=opt.height, mode=opt.mode, view=opt.view)  # fmt: skip
        played = time.perf_counter() - t0
        say(f"played {played:.1f} s; measuring the surface error of what was shown")
        shown = dict(sorted(stats.shown_bytes.items()))
        coding, floor, diagonal = _errors(seq, gvs, gv.frames, shown, transform, opt.samples)
    per_gof = [
        container.bits_per_vertex(b, nv, gvs.header.gof_frames(i % gvs.header.gof_count)) for i, b in shown.items()
    ]
    summary = {
        "frames_shown": stats.frames,
        "frames_due": frames,
        "window": use_window,
        "mean_bpv": stats.bpv,
        "bpv_per_gof": per_gof,
        "stalls": stats.stalls,
        "stall_s": stats.stall_s,
        "coding_rms": coding,
        "remeshing_rms": floor,
        "diagonal": diagonal,  # the frames' mean bounding-box diagonal, as every RMS % is reported
    }
    return summary


def _frame_of(h, i: int) -> tuple[int, int]:
    """(GOF of the file, its middle frame) for play index ``i``."""
    k = i % h.gof_count
    return k, k * h.gof_size + h.gof_frames(k) // 2


def _errors(seq, gvs: GvsFile, frames: np.ndarray, shown: dict[int, int], transform, samples: int):
    """(RMS of what was shown, remeshing RMS, diagonal): means over the GOFs shown, on each
    one's middle frame, decoded and post-processed from the bytes it was shown from (the
    source mesh where the file has it, as the player draws it); the floor from the
    uncompressed geometry video ``frames``; one reference per frame for both."""
    h = gvs.header
    dec = clipmod.ClipDecoder(h, transform)
    proc = post.processor(h, post.default_steps("source" if h.connectivity else "grid"), transform)
    refs, coding, floor = {}, [], []
    for i, nbytes in shown.items():
        k, t = _frame_of(h, i)
        if t not in refs:
            refs[t] = metrics.OriginalFrame(seq.vertices[t], seq.faces, samples)
            floor.append(refs[t].compare_grid(frames[t], h.chart_labels))
        d = decode.gof(dec, gvs, k, nbytes, proc, bool(h.connectivity))
        faces = seq.faces if d.source else d.faces(t - d.first)
        coding.append(refs[t].compare(d.absolute(t - d.first).reshape(-1, 3).astype(np.float64), faces))
    if not coding:
        return float("nan"), float("nan"), float("nan")
    return (float(np.mean([e.rms for e in coding])), float(np.mean([e.rms for e in floor])),
            float(np.mean([e.diagonal for e in floor])))  # fmt: skip


def report(s: dict) -> str:
    """The summary as text."""
    bpvs = " ".join(f"{b:.2g}" for b in s["bpv_per_gof"])
    where = "in the window" if s["window"] else "as PNG frames"
    d = s["diagonal"]
    return "\n".join([
        f"frames shown     {s['frames_shown']} of {s['frames_due']} due ({where})",
        f"mean bpv shown   {s['mean_bpv']:.3f}   (per GOF, in play order: {bpvs})",
        f"stalls           {s['stalls']} ({s['stall_s']:.2f} s)",
        f"coding RMS       {s['coding_rms']:.3e} ({100 * s['coding_rms'] / d:.4f}% of the diagonal): "
        "what was shown, against the original meshes",
        f"remeshing RMS    {s['remeshing_rms']:.3e} ({100 * s['remeshing_rms'] / d:.4f}% of the diagonal): "
        "the uncompressed geometry video, the floor",
    ])  # fmt: skip
