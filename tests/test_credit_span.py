"""hdl.credit_span: order, no loss, the count, the FIFO never refused, full throughput
with credits_for's credits, and the ready path cut (entry.ready a register)."""

import numpy as np
import pytest
from amaranth.hdl import unsigned
from amaranth.sim import Simulator

from hdl.credit_span import CreditSpan, credits_for
from tb.amaranth_sim import StreamEnds
from tb.formal_stages import CreditSpanHarness


def _run(latency, credits, p_valid, p_ready, n, seed, *, fifo_depth=None, p_go=1.0):
    """Random entry valid and exit ready; returns (sent, received, clocks, faults), the
    faults the clocks where the FIFO refused a write or the count was not the fragments
    in the delay line plus the FIFO's words. Asserts every clock: the stream rule on
    exit, entry.ready independent of exit.ready in the same clock, count <= credits."""
    dut = CreditSpanHarness(latency, credits, fifo_depth=fifo_depth)
    span = dut.span
    rng = np.random.default_rng(seed)
    sent, clocks, overflows = [], [0], [0]
    ends = StreamEnds(dut)
    got = ends.got
    line = [0] * latency  # the valid bits in the delay line, oldest last

    async def bench(ctx):
        k = 0
        while len(got) < n and clocks[0] < 40 * n + 1000:
            send = k < n and rng.random() < p_valid
            ready = bool(rng.random() < p_ready)
            go = bool(rng.random() < p_go)  # the stand-in's stages advance
            ctx.set(dut.go, go)
            ctx.set(dut.i.valid, send)
            ctx.set(dut.i.payload, k if send else 0xFFFF)
            r0 = ends.ready(ctx, ready, "entry.ready follows exit.ready")
            assert ctx.get(dut.in_line) == sum(line)
            ends.receive(ctx, ready, "stream rule broken on exit")
            assert ctx.get(span.count) <= credits
            overflows[0] += bool(ctx.get(span.overflow)
                                 or ctx.get(span.count) != sum(line) + ctx.get(span.fifo.level))
            taken = send and r0
            if taken:
                sent.append(k)
                k += 1
            if latency and go:
                line[:] = [int(taken), *line[:-1]]
            clocks[0] += 1
            await ctx.tick()

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(bench)
    sim.run()
    return sent, got, clocks[0], overflows[0]


@pytest.mark.parametrize(("latency", "credits", "p_valid", "p_ready", "seed"), [
    (10, credits_for(10), 0.9, 0.3, 1), (10, 3, 0.9, 0.5, 2), (1, 1, 0.8, 0.8, 3),
    (0, 2, 1.0, 0.5, 9), (30, credits_for(30), 1.0, 0.1, 4), (7, 20, 0.5, 0.9, 5)])
def test_in_order_none_lost_never_refused(latency, credits, p_valid, p_ready, seed):
    sent, got, _, overflows = _run(latency, credits, p_valid, p_ready, 1500, seed)
    assert got == sent == list(range(1500))
    assert overflows == 0


@pytest.mark.parametrize("latency", [0, 5, 40, 134])
def test_one_fragment_per_clock_with_latency_plus_3_credits(latency):
    """entry.ready never drops while exit is always ready: n fragments in n clocks,
    out latency + 2 clocks later; so with credits_for's too."""
    n = 600
    for credits in (latency + 3, credits_for(latency)):
        sent, got, clocks, _ = _run(latency, credits, 1.0, 1.0, n, 6)
        assert got == sent == list(range(n))
        assert clocks == n + latency + 2, credits


@pytest.mark.parametrize("latency", [0, 5, 40])
def test_fewer_credits_lose_throughput(latency):
    """The throughput check can fail: one credit below the round trip, the span waits."""
    n = 600
    _, got, clocks, _ = _run(latency, latency + 2, 1.0, 1.0, n, 7)
    assert got == list(range(n)) and clocks > n + latency + 2


def test_a_short_fifo_is_refused_a_write():
    """With a FIFO of fewer words than the credits, a stalled exit makes the span offer
    a fragment the FIFO cannot take: the overflow flag, and a fragment lost; and with
    2 credits, 2 words are too few (so the FIFO has credits + 1)."""
    sent, got, _, overflows = _run(10, 16, 1.0, 0.05, 300, 8, fifo_depth=15)
    assert overflows > 0 and got != sent
    sent, got, _, overflows = _run(0, 2, 1.0, 0.5, 300, 9, fifo_depth=2)
    assert overflows > 0 and got != sent


@pytest.mark.parametrize("bad", [0, -1, 2.0, True, None])
def test_credits_must_be_a_positive_int(bad):
    with pytest.raises(ValueError, match="credits must be a positive int"):
        CreditSpan(unsigned(4), unsigned(4), bad)


def test_credits_for():
    assert [credits_for(n) for n in (0, 1, 5, 6, 134)] == [4, 4, 8, 16, 256]
    assert all(n + 3 <= credits_for(n) < 2 * (n + 3) for n in range(300))
    for bad in (-1, 2.0, True):
        with pytest.raises(ValueError, match="latency must be a non-negative int"):
            credits_for(bad)


@pytest.mark.parametrize(("latency", "seed"), [(0, 10), (6, 11), (20, 12)])
def test_stages_that_stall_lose_nothing(latency, seed):
    """With the stand-in's stages held 40% of the clocks (as a test's stall gates hold
    the pipeline's), entry.ready follows first.ready: in order, none lost, the count
    right at every clock."""
    sent, got, _, faults = _run(latency, credits_for(latency), 0.9, 0.6, 1500, seed, p_go=0.6)
    assert got == sent == list(range(1500))
    assert faults == 0
