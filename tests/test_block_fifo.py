"""hdl.block_fifo: clock for clock the FIFO it stands for (Amaranth's SyncFIFOBuffered),
mapped by Yosys without collision logic, and its netlist under Icarus the same again."""


import numpy as np
import pytest
from amaranth.hdl import Module, unsigned
from amaranth.lib import fifo, stream, wiring
from amaranth.lib.wiring import In, Out
from amaranth.sim import Simulator

from hdl.block_fifo import BlockFIFO
from tests.test_ecp5 import run_under_icarus, synthesise


class _Pair(wiring.Component):
    """A BlockFIFO and a SyncFIFOBuffered of the same size on the same inputs."""

    def __init__(self, width, depth):
        self.block = BlockFIFO(width=width, depth=depth)
        self.plain = fifo.SyncFIFOBuffered(width=width, depth=depth)
        super().__init__({"w_data": In(width), "w_en": In(1), "r_en": In(1)})

    def elaborate(self, platform):
        m = Module()
        m.submodules.block, m.submodules.plain = self.block, self.plain
        for q in (self.block, self.plain):
            m.d.comb += [q.w_data.eq(self.w_data), q.w_en.eq(self.w_en), q.r_en.eq(self.r_en)]
        return m


@pytest.mark.parametrize("depth", [2, 3, 4, 5, 17, 64])
def test_same_as_sync_fifo_buffered_every_clock(depth):
    dut = _Pair(12, depth)
    rng = np.random.default_rng(depth)
    seen = {"full": 0, "read": 0}

    async def bench(ctx):
        for clock in range(3000):
            phase = (clock // 200) % 3  # filling, draining, mixed
            p_w, p_r = ((0.9, 0.2), (0.2, 0.9), (0.6, 0.6))[phase]
            ctx.set(dut.w_en, int(rng.random() < p_w))
            ctx.set(dut.r_en, int(rng.random() < p_r))
            ctx.set(dut.w_data, int(rng.integers(0, 1 << 12)))
            for name in ("w_rdy", "r_rdy", "level"):
                got, want = ctx.get(getattr(dut.block, name)), ctx.get(getattr(dut.plain, name))
                assert got == want, f"clock {clock}: {name} {got} != {want}"
            if ctx.get(dut.plain.r_rdy):
                assert ctx.get(dut.block.r_data) == ctx.get(dut.plain.r_data), f"clock {clock}"
                seen["read"] += ctx.get(dut.r_en)
            seen["full"] += ctx.get(dut.plain.level) == depth
            await ctx.tick()

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(bench)
    sim.run()
    assert seen["full"] > 10 and seen["read"] > 500  # the traffic filled it and read it


@pytest.mark.parametrize("depth", [0, 1, -3, 2.0, True])
def test_depth_must_be_two_or_more(depth):
    with pytest.raises(ValueError, match="depth must be an int of at least 2"):
        BlockFIFO(width=8, depth=depth)


class _Stream(wiring.Component):
    """A FIFO as a stream pair, for the netlist bench of tests/test_ecp5.py."""

    def __init__(self, cls, width, depth):
        self.q = cls(width=width, depth=depth)
        super().__init__({"i": In(stream.Signature(unsigned(width))),
                          "o": Out(stream.Signature(unsigned(width)))})

    def elaborate(self, platform):
        m = Module()
        m.submodules.q = q = self.q
        m.d.comb += [q.w_data.eq(self.i.payload), q.w_en.eq(self.i.valid),
                     self.i.ready.eq(q.w_rdy), self.o.payload.eq(q.r_data),
                     self.o.valid.eq(q.r_rdy), q.r_en.eq(self.o.ready)]
        return m


def _amaranth_trace(dut, vectors, pattern) -> list[str]:
    """The bench of tests/test_ecp5.py (TB) replayed in Amaranth's simulator: the
    same lines, "i_valid o_ready i_ready o_valid o_payload" a clock."""
    lines = []

    async def bench(ctx):
        sent, i_valid, took = 0, 0, False
        for bits in map(int, pattern):
            if took:
                sent, i_valid = sent + 1, 0
            if not i_valid and sent < len(vectors) and bits & 1:
                i_valid = 1
                ctx.set(dut.i.payload, int(vectors[sent]))
            ctx.set(dut.i.valid, i_valid)
            ctx.set(dut.o.ready, bits >> 1)
            i_ready, o_valid = ctx.get(dut.i.ready), ctx.get(dut.o.valid)
            lines.append(f"{i_valid} {bits >> 1} {i_ready} {o_valid} "
                         f"{ctx.get(dut.o.payload):05x}")
            took = bool(i_valid and i_ready)
            await ctx.tick()

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(bench)
    sim.run()
    return lines


@pytest.mark.parametrize("depth", [257, 300])
def test_netlist_has_no_collision_logic_and_runs_as_the_class(tmp_path, depth):
    """Synthesized (Yosys synth_ecp5, as hdl/synth.py): one DP16KD, and in the fabric only
    the pointers, the level and the valid bit (SyncFIFOBuffered's netlist: a register
    and a multiplexer per data bit more). Under Icarus, the DP16KD model stopping at a
    read of the word being written, its trace equals Amaranth's of the class, clock by
    clock, outputs included while the output is held."""
    width = 18
    plain_cells = synthesise(_Stream(fifo.SyncFIFOBuffered, width, depth), "plain",
                             tmp_path / "plain")[1]
    netlist, cells = synthesise(_Stream(BlockFIFO, width, depth), "bfifo", tmp_path)
    assert cells["DP16KD"] == 1
    assert cells.get("TRELLIS_FF", 0) <= 4 * (depth - 1).bit_length() + 4
    assert plain_cells.get("TRELLIS_FF", 0) >= cells.get("TRELLIS_FF", 0) + width
    rng = np.random.default_rng(depth)
    n, cycles = 3000, 5000
    vectors = rng.integers(0, 1 << width, n)
    # bursts: long runs of writes without reads fill it, then the reverse drains it
    phase = (np.arange(cycles) // 400) % 3
    p_valid = np.choose(phase, [1.0, 0.3, 0.7])
    p_ready = np.choose(phase, [0.05, 0.95, 0.7])
    pattern = (rng.random(cycles) < p_valid).astype(int) | (rng.random(cycles) < p_ready) << 1
    got = run_under_icarus(netlist, "bfifo", width, width, vectors, pattern)
    want = _amaranth_trace(_Stream(BlockFIFO, width, depth), vectors, pattern)
    assert len(got) == len(want) == cycles
    full = 0
    for clock, (g, w) in enumerate(zip(got, want, strict=True)):
        gv, wv = g.split(), w.split()
        assert gv[:4] == wv[:4], f"clock {clock}: netlist {g} != class {w}"
        if wv[3] == "1":  # the payload is defined only while valid
            assert int(gv[4], 16) == int(wv[4], 16), f"clock {clock}: netlist {g} != class {w}"
        full += wv[2] == "0"
    assert full > 50  # the FIFO was full (writes refused) for a while
