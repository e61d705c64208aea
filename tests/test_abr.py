"""The throughput estimator, the ABR rules, and a short real-time session through the shaper."""

import asyncio
import math

import pytest

pytest.importorskip("aiohttp")

from geovideo.codec import encode_clip, synthetic  # noqa: E402
from geovideo.codec.clip import NumpyTransform  # noqa: E402
from geovideo.net.abr import EmbeddedRule, LadderRule, ThroughputEstimator, rms_at  # noqa: E402
from geovideo.net.server import BackgroundServer, Server  # noqa: E402
from geovideo.net.session import Session  # noqa: E402
from geovideo.net.shaping import Schedule  # noqa: E402


def test_estimator_believes_drops_at_once_and_rises_slowly():
    e = ThroughputEstimator(prior=2e6)
    for _ in range(20):
        e.add(125_000, 0.5)  # 2 Mbit/s
    assert e.estimate == pytest.approx(2e6, rel=0.01)
    e.add(12_500, 0.5)  # one slow download: 200 kbit/s, believed at once
    assert e.estimate < 1.0e6
    e.add(1_250_000, 0.5)  # one fast one: 20 Mbit/s; the slow average holds the estimate back
    fast, slow = e.averages
    assert e.estimate == slow < fast and e.estimate < 1e7
    before = e.estimate
    e.add(16384, 0.001)  # a burst: weighted by its millisecond, it hardly counts
    assert e.estimate == pytest.approx(before, rel=0.02)
    for _ in range(20):
        e.add(1_250_000, 0.5)  # and a rise that lasts is believed
    assert e.estimate == pytest.approx(2e7, rel=0.05)


def test_rules_choose_within_the_gof_and_the_throughput():
    rule = EmbeddedRule(gof_seconds=0.5, target=2.0)
    low, high = rule.choose(0, 10**6, 0.0, 2e6), rule.choose(0, 10**6, 3.0, 2e6)
    assert 512 <= low < high <= 2e6 * 0.5 / 8
    assert rule.choose(0, 1000, 3.0, 1e9) == 1000  # never past the GOF's end
    assert rule.top_up({}, 5.0, 2e6) is None
    steep = ((100, 1e-2), (5000, 1e-6))  # a GOF whose next bytes buy a lot
    flat = ((100, 1e-6), (5000, 9e-7))  # one already near its floor
    held = {3: (100, flat), 4: (100, steep)}
    assert rule.top_up(held, 1.0, 2e6) is None  # buffer below target
    k, want = rule.top_up(held, 3.0, 2e6)
    assert k == 4 and 100 < want <= 5000  # the largest error drop per byte
    assert rule.top_up({3: (5000, steep)}, 3.0, 2e6) is None  # nothing left to refine
    ladder = LadderRule(gof_seconds=0.5)
    rungs = [ladder.choose(0, 10**7, 1.0, r) for r in (1e5, 1e6, 2e6, 1e8)]
    assert rungs == [int(3e5 * 0.5 / 8), int(8e5 * 0.5 / 8), int(1.6e6 * 0.5 / 8), int(6.4e6 * 0.5 / 8)]
    assert ladder.top_up({3: (1, 5)}, 10.0, 1e9) is None


def test_rms_from_breakpoints():
    points = ((10, 1e-2), (100, 1e-4), (1000, 1e-6))
    assert rms_at(points, 5) == pytest.approx(0.1)
    assert rms_at(points, 100) == pytest.approx(1e-2)
    assert rms_at(points, 55) == pytest.approx(math.sqrt(1e-3), rel=1e-6)  # log-linear halfway
    assert rms_at(points, 10**6) == pytest.approx(1e-3)
    assert math.isnan(rms_at((), 5))


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    root = tmp_path_factory.mktemp("clips")
    clip = synthetic.wobbling_sphere(32, 64, facets=24)
    (root / "c.gvs").write_bytes(encode_clip(clip, transform=NumpyTransform()))
    return root


@pytest.mark.parametrize("rule", [EmbeddedRule(16 / 30), LadderRule(16 / 30)], ids=["ours", "baseline"])
def test_a_short_session_plays_through(folder, rule):
    with BackgroundServer(Server(folder, Schedule.constant(2e6))) as url:
        stats = asyncio.run(asyncio.wait_for(Session(url + "/c.gvs", rule, 3.0).run(), 30))
    assert len(stats.shown_bytes) == math.ceil(3.0 / (16 / 30)) and all(b > 0 for b in stats.shown_bytes)
    assert stats.startup_s < 2.0 and all(math.isfinite(r) for r in stats.shown_rms)
    assert stats.bytes_fetched >= sum(stats.shown_bytes)
