"""hdl.skid: order, no loss, the stream rules, full throughput, and the ready path cut."""

import numpy as np
import pytest
from amaranth.hdl import unsigned
from amaranth.sim import Simulator

from hdl.skid import SkidBuffer
from tb.amaranth_sim import StreamEnds


def _run(p_valid, p_ready, n, seed):
    """Random valid and ready; returns (received payloads, clocks, checks made)."""
    dut = SkidBuffer(unsigned(16))
    rng = np.random.default_rng(seed)
    sent, clocks = [], [0]
    ends = StreamEnds(dut)
    got = ends.got

    async def bench(ctx):
        k = 0
        while len(got) < n and clocks[0] < 20 * n:
            send = k < n and rng.random() < p_valid
            ready = bool(rng.random() < p_ready)
            ctx.set(dut.i.valid, send)
            ctx.set(dut.i.payload, k if send else 0xFFFF)
            # i.ready is a register: o.ready in this clock does not change it
            r0 = ends.ready(ctx, ready, "i.ready follows o.ready in the same clock")
            ends.receive(ctx, ready, "stream rule broken")
            if send and r0:
                sent.append(k)
                k += 1
            clocks[0] += 1
            await ctx.tick()

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(bench)
    sim.run()
    return sent, got, clocks[0]


@pytest.mark.parametrize(("p_valid", "p_ready", "seed"), [
    (0.9, 0.5, 1), (0.5, 0.9, 2), (0.8, 0.8, 3), (1.0, 0.3, 4)])
def test_in_order_none_lost_under_stalls(p_valid, p_ready, seed):
    sent, got, _ = _run(p_valid, p_ready, 2000, seed)
    assert got == sent == list(range(2000))


def test_one_transfer_per_clock():
    _, got, clocks = _run(1.0, 1.0, 500, 5)
    assert got == list(range(500)) and clocks == 501  # one clock of latency


def test_the_check_sees_a_lost_transfer(monkeypatch):
    """A skid buffer that drops the transfer it should keep fails the order check."""
    from amaranth.hdl import Module

    def broken(self, platform):
        m = Module()
        m.d.comb += self.i.ready.eq(1)  # no skid register: a stalled transfer is lost
        with m.If(~self.o.valid | self.o.ready):
            m.d.sync += [self.o.payload.eq(self.i.payload), self.o.valid.eq(self.i.valid)]
        return m

    monkeypatch.setattr(SkidBuffer, "elaborate", broken)
    with pytest.raises(AssertionError):
        sent, got, _ = _run(0.9, 0.5, 300, 6)
        assert got == sent
