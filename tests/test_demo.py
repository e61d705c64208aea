"""``geovideo demo`` end to end, headless and small: convert, encode, serve through the
drop-and-recover trace, play, summarize (skipped without EGL)."""

import json

import pytest

from geovideo.player.cli import main


def test_demo_streams_through_the_bandwidth_drop_and_reports(tmp_path, capsys):
    try:
        from geovideo.player import render

        render.headless_context()
    except Exception as e:  # no moderngl, no EGL, no GL 3.3
        pytest.skip(f"no headless OpenGL: {e}")
    out, summary = tmp_path / "frames", tmp_path / "demo.json"
    assert main(["demo", "--headless", "--seconds", "6", "--frames", "16", "--subdivisions", "4", "--size", "64",
                 "--cut-rounds", "2", "--samples", "4000", "--width", "160", "--height", "120", "--out", str(out),
                 "--json", str(summary), "-q"]) == 0  # fmt: skip
    text = capsys.readouterr().out
    assert "frames shown" in text and "remeshing RMS" in text
    s = json.loads(summary.read_text())
    assert s["frames_shown"] == len(list(out.glob("frame_*.png"))) >= s["frames_due"] // 3
    bpv = s["bpv_per_gof"]
    assert len(bpv) >= 6 and min(bpv) < 0.5 * max(bpv)  # the drop shows, and playback goes on through it
    # the source mesh with its refinement may go below the geometry video's floor, never to nothing
    assert s["remeshing_rms"] > 0 and 0 < s["coding_rms"] < 20 * s["remeshing_rms"]
