"""Sessions in simulated time: the virtual clock, the link model, outages, and determinism."""

import asyncio
import math

import pytest

pytest.importorskip("aiohttp")

from geovideo.codec import encode_clip  # noqa: E402
from geovideo.codec.mesh import synthetic
from geovideo.codec.transform import NumpyTransform  # noqa: E402
from geovideo.net.abr import BolaRule, DynamicRule, EmbeddedRule, ThroughputRule  # noqa: E402
from geovideo.net.shaping import BURST, Schedule, TokenBucket, now  # noqa: E402
from geovideo.net.simulate import SimulatedLink, SimulationError, VirtualLoop, simulate  # noqa: E402

GOF_S = 16 / 30


@pytest.fixture(scope="module")
def data():
    return encode_clip(synthetic.wobbling_sphere(32, 64, facets=24), transform=NumpyTransform())


def run(coro):
    with asyncio.Runner(loop_factory=VirtualLoop) as runner:
        return runner.run(coro)


def test_the_virtual_clock_jumps_to_timers():
    async def sleeps():
        t0 = now()
        await asyncio.sleep(100.0)
        await asyncio.wait_for(asyncio.sleep(1.0), 5.0)
        return now() - t0

    assert run(sleeps()) == pytest.approx(101.0)


def test_a_task_waiting_for_nothing_is_an_error():
    async def forever():
        await asyncio.get_running_loop().create_future()

    with pytest.raises(SimulationError):
        run(forever())


def test_the_link_paces_by_the_trace_after_the_round_trip(data):
    async def fetch():
        async with SimulatedLink(data, Schedule.constant(1e6), rtt=0.08) as link:
            t0 = now()
            got = await link.fetch(0, 125_000)
            return len(got), now() - t0, link.latency

    n, seconds, latency = run(fetch())
    assert n == 125_000 and latency == pytest.approx(0.08, abs=0.01)
    assert seconds == pytest.approx(0.08 + (125_000 - 16384) * 8 / 1e6, abs=0.02)  # past the bucket's first burst


def test_a_deadline_keeps_the_prefix(data):
    async def fetch():
        async with SimulatedLink(data, Schedule.constant(8e5)) as link:
            got = await link.fetch(0, 200_000, deadline=now() + 0.58)
            return len(got)

    assert 60_000 <= run(fetch()) <= 16384 + 50_000  # the first burst, then half a second at 100 KB/s


def test_an_outage_stalls_the_ladder_but_the_session_ends(data):
    trace = Schedule.parse("0 2Mbit\n2 0\n6 2Mbit\n")
    assert trace.rate_at(3) == 0 and trace.bits_until(7) == 2e6 * 2 + 2e6 * 1

    async def take():
        bucket = TokenBucket(trace, now())
        await asyncio.sleep(2.5)
        bucket.tokens = 0
        await bucket.take(20_000)
        return now()

    assert run(take()) >= 6.0  # nothing passes until the outage ends
    for rule in (EmbeddedRule(GOF_S, 1.0, max_buffer=2.0, top=2.0), ThroughputRule(GOF_S, max_buffer=2.0, top=2.0)):
        stats = simulate(data, rule, trace, 10.0)
        assert len(stats.shown_bytes) == math.ceil(10.0 / GOF_S)
        assert stats.stalls >= 1 and stats.stall_s > 0.5  # the 4 s outage outlasts a 2 s buffer


@pytest.mark.parametrize("make", [EmbeddedRule, ThroughputRule, BolaRule, DynamicRule])
def test_simulated_sessions_play_through_and_repeat_exactly(data, make):
    trace = Schedule.parse("0 3Mbit\n4 400kbit\n8 3Mbit\n")
    a, b = simulate(data, make(GOF_S), trace, 12.0), simulate(data, make(GOF_S), trace, 12.0)
    assert a.shown_bytes == b.shown_bytes and a.stall_s == b.stall_s and a.startup_s == b.startup_s
    assert len(a.shown_bytes) == math.ceil(12.0 / GOF_S) and all(n > 0 for n in a.shown_bytes)
    assert 0 < a.startup_s < 1.0
    assert a.bytes_fetched <= 3e6 * 12 / 8  # never more than the link carried


@pytest.mark.parametrize("make", [EmbeddedRule, ThroughputRule, BolaRule, DynamicRule])
def test_no_session_passes_the_qoe_ceiling(data, make, tmp_path):
    from geovideo.codec import GvsFile
    from geovideo.net.qoe import Quality, ceiling, qoe

    trace = Schedule.parse("0 400kbit\n4 100kbit\n6 0\n7 400kbit\n")
    stats = simulate(data, make(GOF_S), trace, 12.0)
    path = tmp_path / "c.gvs"
    path.write_bytes(data)
    quality, shown = Quality.from_index(GvsFile(path).gofs, 1.0), len(stats.shown_bytes)
    got = qoe(stats.shown_bytes, stats.stall_s, stats.startup_s, quality, mu=10.0)["qoe"]
    bound = ceiling(quality, shown, lambda w: BURST + trace.bits_until(w + (shown - 1) * GOF_S) / 8, 10.0,
                    longest=stats.stall_s + stats.startup_s)  # fmt: skip
    assert got <= bound
    assert bound < ceiling(quality, shown, lambda w: 1e12, 10.0, longest=0.0)  # the link, not the clip, binds


def test_overlapping_requests_keep_the_link_busy_and_each_gof_a_prefix(data):
    """With a request sent a round trip before the last one ends, the link idles less, and
    every GOF still arrives as one run of its bytes from the start (what a decoder needs)."""
    from geovideo.codec import container
    from geovideo.net.session import Session

    header, gofs = container.parse(data)
    trace, rtt = Schedule.constant(1.5e6), 0.2

    def session(overlap):
        got: dict[int, bytearray] = {}
        sink = lambda i, chunk: got.setdefault(i, bytearray()).extend(chunk)  # noqa: E731
        s = Session(
            "sim://c", EmbeddedRule(GOF_S), 16.0, sink, fetcher=SimulatedLink(data, trace, rtt), overlap=overlap
        )
        return run(s.run()), got

    (one, _), (two, got) = session(False), session(True)
    assert two.stalls == 0 and two.bytes_fetched > 1.05 * one.bytes_fetched  # the round trips were idle
    assert two.bytes_fetched <= BURST + 1.5e6 * (16.0 + 2) / 8
    for i, chunks in got.items():
        g = gofs[i % len(gofs)]
        assert bytes(chunks) == data[g.offset : g.offset + len(chunks)]


def test_a_gof_plays_from_the_bytes_that_came_before_its_fetch_ends(data, monkeypatch):
    """Every prefix of a GOF is a stream: play starts on what came of a long first fetch."""
    import geovideo.net.client as client
    from geovideo.codec import container

    monkeypatch.setattr(client, "FIRST_REQUEST", 256)  # GOF 0's bytes come by its own fetch

    class Greedy(EmbeddedRule):
        def choose(self, gof, length, buffer_s, link, points=()):
            return length  # the whole GOF, whatever the link

    header, gofs = container.parse(data)
    stats = simulate(data, Greedy(GOF_S), Schedule.constant(2e5), 3.0)
    assert gofs[0].length * 8 / 2e5 > 2.0  # the first fetch alone takes over 2 s
    assert stats.startup_s <= 0.81 and 0 < stats.shown_bytes[0] < gofs[0].length


def test_a_deferred_connectivity_block_comes_when_the_bytes_it_unlocks_are_affordable(source_clip, monkeypatch):
    import geovideo.net.client as client
    from geovideo.codec import container

    monkeypatch.setattr(client, "FIRST_REQUEST", 256)  # the block then lies past the first request
    h, gofs = container.parse(source_clip)
    assert all(a < g.length for a, g in zip(h.heads, gofs))  # a refinement follows each GOF's geometry video
    stats = simulate(source_clip, EmbeddedRule(8 / 30), Schedule.constant(1e6), 8.0)
    # GOF 0 was cut to its geometry video, which the link could more than afford: the block came next
    assert stats.stalls == 0 and stats.shown_bytes[0] <= h.heads[0] and stats.source_s < stats.startup_s + 8 / 30
    assert min(stats.shown_bytes[2:]) > max(h.heads)  # the refinement from then on


def test_a_deferred_connectivity_block_waits_for_a_buffer_otherwise(source_clip_unrefined, monkeypatch):
    import geovideo.net.client as client
    from geovideo.net import session

    monkeypatch.setattr(client, "FIRST_REQUEST", 256)
    stats = simulate(source_clip_unrefined, EmbeddedRule(8 / 30), Schedule.constant(1e6), 8.0)
    assert stats.stalls == 0 and stats.startup_s < stats.source_s < 8.0  # after start-up, nothing cut for it
    monkeypatch.setattr(session, "SOURCE_BUFFER", 2 * session.SOURCE_BUFFER)
    later = simulate(source_clip_unrefined, EmbeddedRule(8 / 30), Schedule.constant(1e6), 8.0)
    assert later.source_s > stats.source_s + 0.5  # it waited for the longer buffer
