"""The player's decode pipeline and playback clock (no rendering)."""

import os
import sys

import numpy as np
import pytest

from geovideo.codec import clip, container, encode, post
from geovideo.codec.transform import NumpyTransform
from geovideo.player.pipeline import DECODE_NICENESS, DecodePipeline, PlaybackClock, locate


@pytest.fixture(scope="module")
def stream(converted):
    gv = converted
    data = encode.encode_clip(gv.frames, vertices=gv.vertices, gof_size=8, transform=NumpyTransform(),
                            side=post.side_info(gv.frames, gv.features))  # fmt: skip
    header, gofs = container.parse(data, len(data))
    return data, header, gofs


def test_growing_bytes_are_decoded_again_and_sharpen(stream):
    data, header, gofs = stream
    g = gofs[0]
    full, _ = clip.ClipDecoder(header, NumpyTransform()).decode_gof(0, data[g.offset : g.offset + g.length])
    errors = []
    with DecodePipeline(header, [g.length for g in gofs], NumpyTransform(), steps=()) as p:
        done = 0
        for part in (g.length // 64, g.length // 16, g.length // 4, g.length):
            p.add(0, data[g.offset + done : g.offset + part])
            done = part
            d = p.wait_for(0, part)
            assert d is not None and d.nbytes == part
            errors.append(float(np.abs(d.frames - full).mean()))
        assert p.decodes == 4
        p.add(0, data[g.offset : g.offset + 100])  # more than the GOF holds is ignored
        assert p.held(0) == g.length
    assert errors == sorted(errors, reverse=True) and errors[-1] == 0


@pytest.mark.skipif(sys.platform != "linux", reason="a thread's own nice value is Linux's")
def test_the_decode_thread_runs_below_the_display(stream):
    data, header, gofs = stream
    mine = os.getpriority(os.PRIO_PROCESS, 0)
    with DecodePipeline(header, [g.length for g in gofs], NumpyTransform(), steps=()) as p:
        p.add(0, data[gofs[0].offset : gofs[0].offset + 100])
        assert p.wait_for(0, 100) is not None  # the worker has decoded, so it has set its priority
        assert os.getpriority(os.PRIO_PROCESS, p._thread.native_id) == min(19, mine + DECODE_NICENESS)
    assert os.getpriority(os.PRIO_PROCESS, 0) == mine  # the caller's own is untouched


def test_small_growth_waits_and_the_store_follows_the_playhead(stream):
    data, header, gofs = stream
    lengths = [g.length for g in gofs]
    with DecodePipeline(header, lengths, NumpyTransform(), capacity=1, growth=2.0) as p:
        g = gofs[0]
        p.add(0, data[g.offset : g.offset + 1000])
        assert p.wait_for(0, 1000).nbytes == 1000
        p.add(0, data[g.offset + 1000 : g.offset + 1500])  # 1.5x: not worth a decode yet
        assert p.wait_for(0, 1500, timeout=0.3).nbytes == 1000
        g1 = gofs[1 % len(gofs)]
        p.add(1, data[g1.offset : g1.offset + 800])  # beyond the window of one GOF: not decoded
        assert p.wait_for(1, 800, timeout=0.3) is None
        p.set_playhead(1)
        assert p.best(0) is None and p.wait_for(1, 800).nbytes == 800
    with pytest.raises(ValueError):
        DecodePipeline(header, lengths, NumpyTransform(), capacity=0)


def test_a_malformed_gof_surfaces_as_the_format_error(stream):
    """What the decode thread met reaches the display side as the codec's one documented
    error, so the command line reports it in a line."""
    from geovideo.codec.errors import FormatError

    _, header, gofs = stream
    with DecodePipeline(header, [g.length for g in gofs], NumpyTransform()) as p:
        p.add(0, b"\xff" * 64)  # a first byte naming 255 bit-planes
        with pytest.raises(FormatError, match="bit-planes"):
            p.wait_for(0, 64, timeout=30)


def test_post_processing_runs_in_the_pipeline(stream):
    data, header, gofs = stream
    g = gofs[0]
    n = g.length // 8
    proc = post.processor(header, ("stitch", "smooth", "triangulate"), NumpyTransform())
    ref, _ = clip.ClipDecoder(header, NumpyTransform()).decode_gof(0, data[g.offset : g.offset + n], proc)
    with DecodePipeline(header, [g.length for g in gofs], NumpyTransform(), steps=post.STEPS) as p:
        p.add(0, data[g.offset : g.offset + n])
        d = p.wait_for(0, n)
    np.testing.assert_allclose(d.frames, ref, atol=1e-6)
    assert d.faces is not None and d.faces.shape == (2 * (header.height - 1) ** 2, 3)


def test_playback_clock_pauses_seeks_and_stalls():
    t = [100.0]
    c = PlaybackClock(30.0, now=lambda: t[0])
    t[0] += 1.0
    assert c.frame() == 30
    c.pause()
    t[0] += 5.0
    assert c.frame() == 30 and c.paused
    c.resume()
    t[0] += 0.5
    assert c.frame() == 45
    c.seek(300)
    assert c.frame() == 300
    c.stall(1.0)
    assert c.frame() == 270


def test_locate_loops_over_the_clip(stream):
    _, header, _ = stream  # 16 frames in GOFs of 8
    assert locate(header, 0) == (0, 0) and locate(header, 9) == (1, 1)
    assert locate(header, 16) == (2, 0) and locate(header, 33) == (4, 1)


def test_a_coarser_level_of_detail_decodes_smaller_frames_without_post_processing(stream):
    data, header, gofs = stream
    g = gofs[0]
    dec = clip.ClipDecoder(header, NumpyTransform())
    full, _ = dec.decode_gof(0, data[g.offset : g.offset + g.length])
    with DecodePipeline(header, [g.length for g in gofs], NumpyTransform(), ("stitch", "smooth"), lod=1) as p:
        assert p.steps == ()  # the side information is for full-size frames
        p.add(0, data[g.offset : g.offset + g.length])
        d = p.wait_for(0, g.length)
    assert d.frames.shape == (full.shape[0], 32, 32, 3)
    assert np.abs(d.frames - full[:, ::2, ::2]).mean() < 0.1 * np.abs(full - full.mean()).mean()
    proc = post.processor(header, ("stitch",), NumpyTransform())
    with pytest.raises(ValueError, match="full-size"):
        dec.decode_gof(0, data[g.offset : g.offset + 100], proc, lod=1)
    with pytest.raises(ValueError, match="level of detail"):
        DecodePipeline(header, [g.length for g in gofs], NumpyTransform(), lod=9)
