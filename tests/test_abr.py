"""The throughput estimator, the ABR rules, and a short real-time session through the shaper."""

import asyncio
import math

import pytest

pytest.importorskip("aiohttp")

from geovideo.codec import encode_clip  # noqa: E402
from geovideo.codec.mesh import synthetic
from geovideo.codec.transform import NumpyTransform  # noqa: E402
from geovideo.net.abr import (  # noqa: E402
    BolaRule,
    DashThroughput,
    Download,
    DynamicRule,
    EmbeddedRule,
    ThroughputEstimator,
    ThroughputRule,
    bytes_for,
    rms_at,
)
from geovideo.net.qoe import Quality, ceiling, qoe  # noqa: E402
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
    fast, slow = e.fast, e.slow
    assert e.estimate == slow < fast and e.estimate < 1e7
    before = e.estimate
    e.add(16384, 0.001)  # a burst: weighted by its millisecond, it hardly counts
    assert e.estimate == pytest.approx(before, rel=0.02)
    for _ in range(20):
        e.add(1_250_000, 0.5)  # and a rise that lasts is believed
    assert e.estimate == pytest.approx(2e7, rel=0.05)


def test_estimator_believes_a_link_far_from_its_prior_after_a_second_of_downloading():
    e = ThroughputEstimator(prior=1e6)
    assert e.estimate == pytest.approx(1e6)  # before any sample: the prior
    for _ in range(10):
        e.add(100_000, 0.1)  # 8 Mbit/s, in short downloads, a second of them in all
    assert e.estimate > 5e6  # the prior counted for half a second of downloading, not for ever
    history = ThroughputEstimator(prior=1e6, prior_s=math.inf)  # a prior as a long history
    for _ in range(10):
        history.add(100_000, 0.1)
    assert history.estimate < 3.5e6


def link(bps: float, rtt: float = 0.0) -> ThroughputEstimator:
    """An estimator that has seen ``bps`` for a long time."""
    e = ThroughputEstimator(prior=bps, prior_s=math.inf)
    e.rtt = rtt
    return e


def test_ours_chooses_within_the_gof_and_the_throughput():
    rule = EmbeddedRule(gof_seconds=0.5, target=2.0)
    low, high = rule.choose(0, 10**6, 0.0, link(2e6)), rule.choose(0, 10**6, 3.0, link(2e6))
    assert 512 <= low < high <= 2e6 * 0.5 / 8
    assert rule.choose(0, 10**6, 3.0, link(2e6, rtt=0.1)) < high  # the round trip is time not spent on bytes
    assert rule.choose(0, 1000, 3.0, link(1e9)) == 1000  # never past the GOF's end
    swing = link(2e6)
    swing.add(12_500, 0.5)  # a dip: the fast average believes it at once, the slow one less
    assert rule.choose(0, 10**6, 1.0, swing) < rule.choose(0, 10**6, 3.0, swing) * 0.5  # a short buffer: the dip
    assert rule.top_up({}, 5.0, link(2e6)) is None


def test_ours_tops_up_the_worst_gof_a_little_at_a_time():
    rule = EmbeddedRule(gof_seconds=0.5, target=2.0)
    poor = ((100, 1e-2), (500_000, 1e-8))
    good = ((100, 1e-6), (500_000, 9e-7))
    held = {3: (100, good), 4: (100, poor), 5: (100, poor)}
    assert rule.top_up(held, 1.0, link(2e6)) is None  # buffer below target
    step = int(2e6 * 0.5 / 4 / 8)  # a quarter of a GOF's worth of the link
    assert rule.top_up({4: (100, poor), 5: (100, poor)}, 3.0, link(2e6)) == (4, 100 + step)  # the earliest of equals
    k, want = rule.top_up(held, 3.0, link(2e6))  # the worst; GOF 3 before it is far better: two steps towards it
    assert k == 4 and want == 100 + 2 * step
    level = ((100, 1e-2), (40_100, 1e-4), (500_000, 1e-8))  # GOF 4 reaches GOF 3's RMS at 40,100 bytes
    assert rule.top_up({3: (100, ((100, 1e-4),)), 4: (100, level)}, 3.0, link(2e6)) == (4, 40_100)  # level with it
    assert EmbeddedRule(0.5, target=2.0, reach=1.0).top_up(held, 3.0, link(2e6)) == (4, 100 + step)
    assert rule.top_up({3: (500_000, poor)}, 3.0, link(2e6)) is None  # nothing left to refine
    near = ((100, 1.1e-2), (500_000, 1e-8))  # RMS 5% worse than poor's: about as bad
    assert rule.top_up({3: (100, poor), 4: (100, near)}, 3.0, link(2e6))[0] == 3  # the earlier goes first
    assert EmbeddedRule(0.5, target=2.0, tie=1.0).top_up({3: (100, poor), 4: (100, near)}, 3.0, link(2e6))[0] == 4
    assert rule.top_up({3: (100, poor), 4: (100, ((100, 2e-2), (500_000, 1e-8)))}, 3.0, link(2e6))[0] == 4  # 41% worse


def feed(rule, bps: float, n: int = 10, seconds: float = 0.5, latency: float = 0.08):
    """``n`` downloads at ``bps`` after ``latency`` seconds of dead time each."""
    for _ in range(n):
        rule.on_download(Download(0, int(bps * seconds / 8), seconds + latency, False, latency))


def test_dash_throughput_is_safe_smoothed_and_ignores_latency():
    t = DashThroughput()
    assert t.safe is None
    t.add_download(Download(0, 62_500, 0.6, False, 0.1))  # 1 Mbit/s once the 0.1 s of latency is left out
    assert t.safe == pytest.approx(0.9e6)  # one sample, corrected for start-up, times the safety factor
    for _ in range(40):
        t.add_download(Download(0, 12_500, 0.6, False, 0.1))  # a lasting drop to 200 kbit/s is believed
    assert t.safe == pytest.approx(0.18e6, rel=0.02)


def test_throughput_rule_takes_the_highest_rung_under_the_safe_throughput():
    rule = ThroughputRule(0.5)
    assert rule.choose(0, 10**7, 0.0, 0.0) == int(1e6 * 0.5 / 8)  # dash.js's first guess, 1 Mbit/s
    for bps, rung in ((1e5, 2.5e5), (1.2e6, 1e6), (2.4e6, 2e6), (1e8, 4e6)):
        rule = ThroughputRule(0.5)
        feed(rule, bps)
        assert rule.choose(0, 10**7, 5.0, 0.0) == int(rung * 0.5 / 8)
    assert rule.choose(0, 1000, 5.0, 0.0) == 1000  # never past the GOF's end
    assert rule.top_up({3: (1, ((5, 1.0),))}, 10.0, 1e9) is None and not rule.prefix_is_playable


def test_bola_follows_the_buffer_and_pauses_when_full():
    rule = BolaRule(0.5, max_buffer=18.0)  # dash.js: a 20 s buffer time for 5 rungs, gp 2.77, Vp 3.61
    assert rule.gp == pytest.approx(math.log(16), rel=1e-6) and rule.vp == pytest.approx(10 / math.log(16))
    feed(rule, 3e6)
    rung = {b: i for i, b in enumerate(rule.rung_bytes(i, 10**7) for i in range(5))}
    assert rung[rule.choose(0, 10**7, 0.0, 0.0)] == 3  # start-up: the throughput's rung (2 Mbit/s under 0.9 x 3)
    assert rung[rule.choose(0, 10**7, 1.0, 0.0)] == 3 and rule.steady  # a GOF buffered: steady from now on
    assert rule.pick(0.5) == 0  # steady and the buffer nearly empty: the bottom rung
    rule.current = 3
    assert rule.pick(18.0) == 3  # BOLA wants the top rung; an up-switch stays at the throughput's rung
    assert rule.pick(10.0) in (1, 2)  # a draining buffer: lower rungs score best
    slow = BolaRule(0.5)
    feed(slow, 2e5)
    slow.choose(0, 10**7, 0.0, 0.0), slow.choose(0, 10**7, 1.0, 0.0)
    assert slow.pick(12.0) == 0 and slow.pick(15.0) is None  # past rung 0's level Vp (1 + gp): wait
    fast = BolaRule(0.5)
    feed(fast, 1e8)
    fast.choose(0, 10**7, 0.0, 0.0), fast.choose(0, 10**7, 1.0, 0.0)
    assert fast.pick(18.0) == 4  # the top rung never waits


def test_dynamic_switches_to_bola_on_a_full_buffer_with_hysteresis():
    rule = DynamicRule(0.5, max_buffer=18.0)
    feed(rule, 3e6)

    def pick(buffer_s):  # as the session does: the buffer level, then the choice
        rule.on_buffer(buffer_s)
        return rule.pick(buffer_s)

    pick(5.0)
    assert not rule.using_bola
    rule.on_buffer(18.0)  # a full buffer, seen while the download loop waits
    assert rule.using_bola
    pick(10.0)
    assert rule.using_bola  # stays above half the target
    pick(8.0)
    assert not rule.using_bola


def test_qoe_sums_quality_and_charges_switches_and_stalls():
    quality = Quality.from_rms([[(100, 1e-2), (1000, 1e-3)], [(100, 1e-2), (1000, 1e-4)]], diagonal=1.0)
    assert quality.db(0, 100) == pytest.approx(40) and quality.db(1, 1000) == pytest.approx(80)
    terms = qoe([100, 1000, 1000], stall_s=1.5, startup_s=0.5, quality=quality, mu=10.0)
    q = [40, 80, 60]  # play index 2 is file GOF 0 again
    assert terms["mean_quality"] == pytest.approx(60)
    assert terms["switch_penalty"] == pytest.approx(40 + 20)
    assert terms["qoe"] == pytest.approx(sum(q) - 60 - 10 * 2.0)


def test_the_ceiling_spreads_the_link_s_bytes_with_hindsight():
    quality = Quality.from_rms([[(100, 1e-2), (1000, 1e-4)]], diagonal=1.0)  # q: 40 up to 100 B, 80 at 1000
    link = lambda w: 1000 + 1000 * w  # noqa: E731  (1000 B before the last GOF starts, then 1000 B/s)
    # no wait: two GOFs share 1000 B, at best one whole and one empty (the hull's line: 120)
    assert ceiling(quality, 2, link, mu=5.0, longest=0.0) == pytest.approx(120)
    # a wait of 1 s buys both whole GOFs (160 - 5); waits are tried 0.05 s apart, each credited the next
    assert 155 <= ceiling(quality, 2, link, mu=5.0, longest=10.0) <= 155 + 5 * 0.05 + 1e-9
    assert 120 <= ceiling(quality, 2, link, mu=500.0, longest=10.0) <= 120 + 0.04 * 50  # waits too dear (+ a step's)
    assert ceiling(quality, 3, lambda w: 1e12, mu=5.0, longest=1.0) == pytest.approx(3 * 80)  # all of it


def test_rms_from_breakpoints():
    points = ((10, 1e-2), (100, 1e-4), (1000, 1e-6))
    assert rms_at(points, 5) == pytest.approx(0.1)
    assert rms_at(points, 100) == pytest.approx(1e-2)
    assert rms_at(points, 55) == pytest.approx(math.sqrt(1e-3), rel=1e-6)  # log-linear halfway
    assert rms_at(points, 10**6) == pytest.approx(1e-3)
    assert math.isnan(rms_at((), 5))
    for rms in (0.2, 0.1, 0.05, math.sqrt(1e-3), 1e-2, 3e-3, 1e-3):
        n = bytes_for(points, rms)
        assert rms_at(points, n) <= rms * (1 + 1e-9) and (n == 10 or rms_at(points, n - 1) > rms * (1 - 1e-3))
    assert bytes_for(points, 1e-4) == bytes_for(points, 1e-9) == 1000 and bytes_for((), 1.0) == 0  # unreachable


def test_ours_gives_harder_content_more_bytes_for_alike_quality():
    easy = ((100, 1e-4), (200_000, 1e-8))
    hard = ((100, 1e-2), (200_000, 1e-6))
    rule = EmbeddedRule(gof_seconds=0.5, target=2.0, smoothing=0.0)  # the level stays at the first GOF's
    plain = rule.choose(0, 10**6, 3.0, link(2e6))  # no breakpoints: the budget alone
    assert rule.choose(0, 10**6, 3.0, link(2e6), easy) == plain  # the first sets the level
    assert rule.choose(1, 10**6, 3.0, link(2e6), hard) == int(1.5 * plain)  # as much as the spread allows
    rule = EmbeddedRule(gof_seconds=0.5, target=2.0, smoothing=0.0)
    rule.choose(0, 10**6, 3.0, link(2e6), hard)
    assert rule.choose(1, 10**6, 3.0, link(2e6), easy) == int(plain / 1.5)
    rule = EmbeddedRule(gof_seconds=0.5, target=2.0, smoothing=0.0)
    rule.choose(0, 10**6, 3.0, link(2e6), easy)
    near = ((100, 1e-4), (200_000, 1e-9))  # a little easier than the first: a little fewer bytes
    assert plain / 1.5 < rule.choose(1, 10**6, 3.0, link(2e6), near) < plain


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    root = tmp_path_factory.mktemp("clips")
    clip = synthetic.wobbling_sphere(32, 64, facets=24)
    (root / "c.gvs").write_bytes(encode_clip(clip, transform=NumpyTransform()))
    return root


@pytest.mark.parametrize("rule", [EmbeddedRule(16 / 30), ThroughputRule(16 / 30)], ids=["ours", "throughput"])
def test_a_short_session_plays_through(folder, rule):
    with BackgroundServer(Server(folder, Schedule.constant(2e6))) as url:
        stats = asyncio.run(asyncio.wait_for(Session(url + "/c.gvs", rule, 3.0).run(), 30))
    assert len(stats.shown_bytes) == math.ceil(3.0 / (16 / 30)) and all(b > 0 for b in stats.shown_bytes)
    assert stats.startup_s < 2.0 and all(math.isfinite(r) for r in stats.shown_rms)
    assert stats.bytes_fetched >= sum(stats.shown_bytes)
