# amaranth: UnusedElaboratable=no
# (the rejection tests build components and modules they never elaborate)
import pytest
from amaranth.hdl import Module, Signal
from amaranth.lib import stream, wiring
from amaranth.lib.wiring import In, Out

from hdl.pipeline import StallPipeline, dsp_mul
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


def test_stall_pipeline_rejects_zero_latency():
    class Dummy(wiring.Component):
        i: In(stream.Signature(8))
        o: Out(stream.Signature(8))

    dut = Dummy()
    with pytest.raises(ValueError, match="latency must be at least 1"):
        StallPipeline(Module(), dut.i, dut.o, 0)
