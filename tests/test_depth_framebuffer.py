# amaranth: UnusedElaboratable=no
# (components whose constructor raises are never elaborated, by design)
import numpy as np
import pytest
from amaranth.hdl import Elaboratable, Module
from amaranth.lib import memory, wiring

from hdl.depth_framebuffer import DepthFramebuffer
from model.depth_framebuffer import (
    DepthFramebufferParams,
    depth_framebuffer_model,
    edge_inputs,
    pack_rgb,
    random_inputs,
)
from model.formats import DEPTH
from tb.amaranth_sim import run_cycle_check


class WithBuffers(Elaboratable):
    """The unit with its two buffers, as the simulation top wires them."""

    def __init__(self, unit):
        self.unit = unit
        self.i, self.o, self.latency = unit.i, unit.o, unit.latency
        n = unit.params.pixels
        self.depth = memory.Memory(shape=24, depth=n, init=[DEPTH.max_code] * n)
        self.color = memory.Memory(shape=24, depth=n, init=[0] * n)

    def elaborate(self, platform):
        m = Module()
        m.submodules.unit, m.submodules.depth, m.submodules.color = (
            self.unit, self.depth, self.color)
        wr = self.depth.write_port()
        wiring.connect(m, self.unit.depth_write, wr)
        wiring.connect(m, self.unit.depth_read, self.depth.read_port(transparent_for=(wr,)))
        wiring.connect(m, self.unit.color_write, self.color.write_port())
        return m


def test_model_equals_sequential_depth_test():
    p = DepthFramebufferParams(x_bits=3, y_bits=2)
    inp = random_inputs(p, np.random.default_rng(0), 5000, pixels=20)
    out = depth_framebuffer_model(p, inp)
    depth = np.full(p.pixels, DEPTH.max_code)
    color = np.zeros(p.pixels, np.int64)
    for k in range(5000):
        a = (inp["y"][k] << 3) | inp["x"][k]
        ok = inp["depth"][k] < depth[a]
        assert out["passed"][k] == ok
        if ok:
            depth[a] = inp["depth"][k]
            color[a] = pack_rgb(inp["red"][k], inp["green"][k], inp["blue"][k])
    np.testing.assert_array_equal(out["depth_buffer"], depth)
    np.testing.assert_array_equal(out["color_buffer"], color)


def test_model_edges_equal_depth_does_not_overwrite():
    out = depth_framebuffer_model(DepthFramebufferParams(), edge_inputs(DepthFramebufferParams()))
    # max depth never passes a cleared buffer; equal depth (second top-1) fails
    assert out["passed"].tolist() == [0, 1, 0, 1, 1, 1, 1, 0]


def test_model_rejects_fragment_outside_buffers():
    with pytest.raises(ValueError, match="outside the 4x4 buffers"):
        depth_framebuffer_model(DepthFramebufferParams(x_bits=2, y_bits=2),
                                {"x": [4], "y": [0], "depth": [0], "red": [0], "green": [0],
                                 "blue": [0]})


@pytest.mark.parametrize("kwargs, message", [({"x_bits": 0}, "x_bits must be in"),
                                             ({"y_bits": 13}, "y_bits must be in"),
                                             ({"x_bits": 2.0}, "x_bits must be an int")])
def test_init_wrong_params(kwargs, message):
    with pytest.raises((ValueError, TypeError), match=message):
        DepthFramebuffer(**kwargs)


def test_rtl_cycle_exact_and_buffers_equal_model():
    dut = WithBuffers(DepthFramebuffer(x_bits=3, y_bits=2))
    p = dut.unit.params
    rng = np.random.default_rng(1)
    edges = edge_inputs(DepthFramebufferParams(x_bits=3, y_bits=2))
    rand = random_inputs(p, rng, 10_000, pixels=24)
    inputs = {k: np.concatenate([edges[k], rand[k]]) for k in rand}
    out = depth_framebuffer_model(p, inputs)
    expected = {k: out[k] for k in ("x", "y", "depth", "red", "green", "blue", "passed")}
    assert 100 < out["passed"].sum() < len(out["passed"]) - 100
    got = {}

    def read_buffers(ctx):
        got["depth"] = [ctx.get(dut.depth.data[a]) for a in range(p.pixels)]
        got["color"] = [ctx.get(dut.color.data[a]) for a in range(p.pixels)]

    res = run_cycle_check(dut, inputs, expected, seed=2, after=read_buffers)
    assert res.stalled_cycles > 100
    np.testing.assert_array_equal(got["depth"], out["depth_buffer"])
    np.testing.assert_array_equal(got["color"], out["color_buffer"])
