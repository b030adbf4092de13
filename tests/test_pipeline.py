# amaranth: UnusedElaboratable=no
# (the rejection tests build components and modules they never elaborate)
import itertools

import numpy as np
import pytest
from amaranth.hdl import Module, Signal, signed, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from hdl.pipeline import StallPipeline, fabric_tree_levels, uses_dsp_block
from model.formats import FABRIC_MUL_BITS
from model.pipeline import StallPipelineModel
from tb.amaranth_sim import run_cycle_check


def test_model_latency_order_and_stall():
    pipe = StallPipelineModel(2)
    assert pipe.outputs(out_ready=False) == (False, None, True)
    assert pipe.clock(True, "a", out_ready=False)
    assert pipe.clock(True, "b", out_ready=False)
    assert pipe.outputs(out_ready=False) == (True, "a", False)  # full and stalled
    assert not pipe.clock(True, "c", out_ready=False)            # c refused
    assert pipe.outputs(out_ready=True) == (True, "a", True)
    assert pipe.clock(True, "c", out_ready=True)
    assert pipe.outputs(out_ready=True)[1] == "b"


def test_model_rejects_bad_latency():
    with pytest.raises(ValueError, match="latency must be a positive int"):
        StallPipelineModel(0)


def test_narrow_products_are_built_in_the_fabric():
    assert not uses_dsp_block(9, FABRIC_MUL_BITS) and uses_dsp_block(9, FABRIC_MUL_BITS + 1)
    assert uses_dsp_block(FABRIC_MUL_BITS + 1, 18) and not uses_dsp_block(18, 1)


class _Product(wiring.Component):
    """``pipe.product`` of the two payload fields, as a unit of latency ``stages``."""

    def __init__(self, a_shape, b_shape, stages):
        self.shapes, self.latency = (a_shape, b_shape), stages
        super().__init__({
            "i": In(stream.Signature(data.StructLayout({"a": a_shape, "b": b_shape}))),
            "o": Out(stream.Signature(data.StructLayout(
                {"p": signed(a_shape.width + b_shape.width + 1)})))})

    def elaborate(self, platform):
        m = Module()
        pipe = StallPipeline(m, self.i, self.o, self.latency)
        m.d.comb += self.o.payload.p.eq(pipe.product(self.i.payload.a, self.i.payload.b,
                                                     name="p", stages=self.latency))
        return m


@pytest.mark.parametrize(("a_shape", "b_shape", "extra"), [
    (signed(9), unsigned(5), 0), (signed(9), unsigned(5), 1), (unsigned(7), unsigned(7), 0),
    (signed(6), signed(5), 0), (signed(6), signed(1), 0), (unsigned(4), signed(2), 1),
    (signed(8), unsigned(8), 1)])
def test_pipelined_product_exhaustive_with_stalls(a_shape, b_shape, extra):
    """pipe.product: every operand pair, in order, under random input gaps and output
    stalls: a * b after the stated clocks (a fabric tree of ceil(log2 n) levels, or a
    MULT18X18D's two), with and without delay registers after it."""
    n = min(a_shape.width, b_shape.width)
    stages = (2 if uses_dsp_block(a_shape.width, b_shape.width) else fabric_tree_levels(n))
    dut = _Product(a_shape, b_shape, stages + extra)

    def codes(shape):
        lo = -(1 << (shape.width - 1)) if shape.signed else 0
        return range(lo, lo + (1 << shape.width))

    pairs = list(itertools.product(codes(a_shape), codes(b_shape)))
    a, b = (np.array(v, dtype=np.int64) for v in zip(*pairs, strict=True))
    # every clock against the stall rule's cycle model, the products in order
    res = run_cycle_check(dut, {"a": a, "b": b}, {"p": a * b}, seed=5, p_valid=0.8,
                          p_ready=0.7)
    assert res.transfers_out == len(pairs) and res.stalled_cycles > 0


def test_pipelined_product_refuses_too_few_clocks():
    m = Module()
    dut = _Product(signed(9), unsigned(5), 3)
    pipe = StallPipeline(m, dut.i, dut.o, 3)
    with pytest.raises(ValueError, match="5-bit operand takes 3 clocks, not 2"):
        pipe.product(Signal(signed(9)), Signal(5), name="p", stages=2)
    with pytest.raises(ValueError, match="MULT18X18D product takes 2 clocks, not 1"):
        pipe.product(Signal(signed(9)), Signal(9), name="q", stages=1)


def test_stall_pipeline_rejects_zero_latency():
    class Dummy(wiring.Component):
        i: In(stream.Signature(8))
        o: Out(stream.Signature(8))

    dut = Dummy()
    with pytest.raises(ValueError, match="latency must be at least 1"):
        StallPipeline(Module(), dut.i, dut.o, 0)


class _Small(wiring.Component):
    """A small unit on a StallPipeline: ``(x + 1) * 5 + 2`` through registers, a product
    and registers again."""

    latency = 6

    def __init__(self):
        super().__init__({"i": In(stream.Signature(data.StructLayout({"x": unsigned(8)}))),
                          "o": Out(stream.Signature(data.StructLayout({"y": unsigned(13)})))})

    def elaborate(self, platform):
        m = Module()
        pipe = StallPipeline(m, self.i, self.o, self.latency)
        m.d.comb += self.o.payload.y.eq(_small_datapath(pipe, self.i.payload.x))
        return m


def _small_datapath(pipe, x):
    """``(x + 1) * 5 + 2`` in 6 stages on ``pipe``: registers, a product, registers."""
    x1 = pipe.reg(x, name="x1")
    x2 = pipe.reg(x1 + 1, name="x2", shape=unsigned(9))
    p4 = pipe.mul(x2, 5, name="p4")
    y5 = pipe.reg(p4 + 2, name="y5", shape=unsigned(13))
    return pipe.reg(y5, name="y6")


def test_stall_pipeline_keeps_the_stall_rule():
    """Every clock against the stall rule, under random gaps and stalls."""
    x = np.arange(256, dtype=np.int64)
    res = run_cycle_check(_Small(), {"x": x}, {"y": (x + 1) * 5 + 2}, seed=3, p_valid=0.7,
                          p_ready=0.6)
    assert res.transfers_out == 256 and res.stalled_cycles > 0


@pytest.mark.parametrize("qualify", [0, 6, -1])
def test_stall_pipeline_rejects_a_qualify_stage_outside_it(qualify):
    dut = _Small()
    want = rf"qualify must be a stage index in \[1, 6\), not {qualify}"
    with pytest.raises(ValueError, match=want):
        StallPipeline(Module(), dut.i, dut.o, 6, qualify=qualify)


class _RamDelayed(wiring.Component):
    """``x`` through ``pipe.ram_delay`` (the block-RAM delay line's twin) then one
    register, as a unit of latency ``cycles + 1``."""

    def __init__(self, cycles):
        self.cycles, self.latency = cycles, cycles + 1
        super().__init__({"i": In(stream.Signature(data.StructLayout({"x": unsigned(20)}))),
                          "o": Out(stream.Signature(data.StructLayout({"y": unsigned(20)})))})

    def elaborate(self, platform):
        m = Module()
        pipe = StallPipeline(m, self.i, self.o, self.latency)
        delayed = pipe.ram_delay(self.i.payload.x, self.cycles, name="x_late")
        m.d.comb += self.o.payload.y.eq(pipe.reg(delayed, name="y"))
        return m


@pytest.mark.parametrize("cycles", [3, 4, 17])
def test_ram_delay_keeps_the_stall_rule(cycles):
    """pipe.ram_delay is a delay of enabled clocks: every clock against the stall
    rule, under random gaps and stalls (the twin; the DP16KD netlist is checked against
    the twin in tests/test_ecp5.py)."""
    rng = np.random.default_rng(cycles)
    x = rng.integers(0, 1 << 20, 300)
    res = run_cycle_check(_RamDelayed(cycles), {"x": x}, {"y": x}, seed=cycles,
                          p_valid=0.7, p_ready=0.6)
    assert res.transfers_out == 300 and res.stalled_cycles > 0


class _Credited(wiring.Component):
    """The ``_Small`` datapath on a pipeline that never stalls (``credits``): its
    results wait in the output FIFO; the unit takes an item only while it has a credit."""

    latency = 6

    def __init__(self, credits):
        self.credits = credits
        super().__init__({"i": In(stream.Signature(data.StructLayout({"x": unsigned(8)}))),
                          "o": Out(stream.Signature(data.StructLayout({"y": unsigned(13)})))})

    def elaborate(self, platform):
        m = Module()
        issue = wiring.Signature({"valid": Out(1), "ready": In(1)}).create()
        self.pipe = pipe = StallPipeline(m, issue, self.o, self.latency, credits=self.credits)
        take = self.i.valid & pipe.credit
        m.d.comb += [self.i.ready.eq(pipe.credit), issue.valid.eq(take), pipe.take.eq(take),
                     pipe.out.y.eq(_small_datapath(pipe, self.i.payload.x))]
        return m


@pytest.mark.parametrize("credits, p_ready", [(1, 0.7), (3, 0.3), (9, 0.9)])
def test_credits_never_stall_and_keep_every_item(credits, p_ready):
    """With credits: every clock against the credit rule (``LightingCycleModel`` with
    one round and no settling is exactly it), every result once, in order, under
    random gaps and stalls; the FIFO fills (refusals) where the output is slow."""
    from model.lighting import LightingCycleModel
    dut = _Credited(credits)
    x = np.arange(256, dtype=np.int64)
    model = LightingCycleModel(_Credited.latency, 1, settle=0, credits=credits)
    res = run_cycle_check(dut, {"x": x}, {"y": (x + 1) * 5 + 2}, seed=4, p_valid=0.8,
                          p_ready=p_ready, model=model, clocks_per_vector=12)
    assert res.transfers_out == 256 and res.stalled_cycles > 0 and res.busy_cycles > 0


def test_stall_pipeline_rejects_bad_credits():
    dut = _Small()
    for bad in (0, -2, 1.5):
        with pytest.raises(ValueError, match="credits must be a positive int"):
            StallPipeline(Module(), dut.i, dut.o, 3, credits=bad)
