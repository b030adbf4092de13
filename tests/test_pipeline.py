# amaranth: UnusedElaboratable=no
# (the rejection tests build components and modules they never elaborate)
import itertools

import numpy as np
import pytest
from amaranth.hdl import Module, Signal, signed, unsigned
from amaranth.lib import stream, wiring
from amaranth.lib.wiring import In, Out
from amaranth.sim import Simulator

from hdl.pipeline import StallPipeline, dsp_mul, fabric_mul, product, uses_dsp_block
from model.formats import FABRIC_MUL_BITS
from model.pipeline import StallPipelineModel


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


def test_dsp_mul_refuses_wide_operands():
    assert len(dsp_mul(Signal(18), Signal(18))) == 36
    with pytest.raises(ValueError, match="19 bits exceeds the 18-bit DSP limit"):
        dsp_mul(Signal(19), Signal(4))


@pytest.mark.parametrize(("a_shape", "b_shape"), [
    (signed(9), unsigned(5)), (signed(12), unsigned(5)), (unsigned(7), unsigned(8)),
    (unsigned(5), signed(9)), (signed(6), signed(5)), (signed(4), signed(1)),
    (unsigned(3), unsigned(1))])
def test_fabric_mul_exhaustive(a_shape, b_shape):
    """Every operand pair: the shift-and-add product equals a * b, in a * b's shape."""
    a, b = Signal(a_shape), Signal(b_shape)
    m = Module()
    y = fabric_mul(m, a, b, name="p")
    assert y.shape() == (a * b).shape()
    out = Signal(y.shape())
    m.d.comb += out.eq(y)

    def codes(shape):
        lo = -(1 << (shape.width - 1)) if shape.signed else 0
        return range(lo, lo + (1 << shape.width))

    seen = []

    async def bench(ctx):
        for x, z in itertools.product(codes(a_shape), codes(b_shape)):
            ctx.set(a, x)
            ctx.set(b, z)
            seen.append((x * z, ctx.get(out)))

    sim = Simulator(m)
    sim.add_testbench(bench)
    sim.run()
    want, got = np.array(seen).T
    assert len(seen) == 1 << (a_shape.width + b_shape.width)
    assert np.array_equal(want, got)


def test_product_builds_narrow_products_in_the_fabric():
    """An operand of at most FABRIC_MUL_BITS bits: adders, no multiply operator."""
    m = Module()
    narrow = product(m, Signal(signed(9)), Signal(FABRIC_MUL_BITS), name="n")
    wide = product(m, Signal(signed(9)), Signal(FABRIC_MUL_BITS + 1), name="w")
    assert not uses_dsp_block(9, FABRIC_MUL_BITS) and uses_dsp_block(9, FABRIC_MUL_BITS + 1)
    assert repr(narrow) == "(sig n_pp6)" and repr(wide).startswith("(*")


def test_stall_pipeline_rejects_zero_latency():
    class Dummy(wiring.Component):
        i: In(stream.Signature(8))
        o: Out(stream.Signature(8))

    dut = Dummy()
    with pytest.raises(ValueError, match="latency must be at least 1"):
        StallPipeline(Module(), dut.i, dut.o, 0)
