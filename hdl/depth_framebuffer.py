"""Depth test and frame-buffer writes, behind memory ports."""

from amaranth.hdl import Cat, Module, unsigned
from amaranth.lib import data, memory, stream, wiring
from amaranth.lib.wiring import In, Out

from hdl.pipeline import StallPipeline
from model.depth_framebuffer import DepthFramebufferParams
from model.formats import DEPTH, PIXEL

__all__ = ["DepthFramebuffer"]


class DepthFramebuffer(wiring.Component):
    """GL_LESS depth test with a one-clock read-modify-write of the depth buffer.

    Contract and model: ``model/depth_framebuffer.py``.

    Parameters
    ----------
    x_bits, y_bits : int
        Buffer address bits, ``addr = {y, x}`` (defaults 9, 9: 512 x 512).

    Members
    -------
    i : ``In(stream.Signature(StructLayout({"x", "y": PIXEL, "depth": DEPTH,
        "red", "green", "blue": unsigned(8)})))``
    o : ``Out(stream.Signature(...the same fields... + "passed": unsigned(1)))``
        Every fragment, with the result of its depth test.
    depth_read : ``In(memory.ReadPort.Signature(addr_width=A, shape=24))``
        To a synchronous read port of the depth buffer that is *transparent* for
        ``depth_write`` (the simulation top builds it so): the next fragment's read and
        this fragment's write happen on the same clock edge, and transparency hands the
        new depth straight over, so back-to-back fragments on one pixel need no stall.
    depth_write, color_write : ``In(memory.WritePort.Signature(addr_width=A, shape=24))``
        Depth buffer and frame buffer (RGB888, red in the low byte) write ports.

    Latency 2 (1: depth read; 2: compare and write, output register); one fragment
    per clock when ``o`` is not stalled. No multipliers; one 24-bit comparator.
    """

    latency = 2

    def __init__(self, *, x_bits=9, y_bits=9):
        self.params = p = DepthFramebufferParams(x_bits=x_bits, y_bits=y_bits)
        fields = {"x": unsigned(PIXEL.width), "y": unsigned(PIXEL.width),
                  "depth": unsigned(DEPTH.width), "red": unsigned(8), "green": unsigned(8),
                  "blue": unsigned(8)}
        self.input_layout = data.StructLayout(fields)
        self.output_layout = data.StructLayout({**fields, "passed": unsigned(1)})
        port = {"addr_width": p.addr_bits, "shape": unsigned(24)}
        super().__init__({
            "i": In(stream.Signature(self.input_layout)),
            "o": Out(stream.Signature(self.output_layout)),
            "depth_read": In(memory.ReadPort.Signature(**port)),
            "depth_write": In(memory.WritePort.Signature(**port)),
            "color_write": In(memory.WritePort.Signature(**port)),
        })

    def elaborate(self, platform):
        p = self.params
        m = Module()
        pipe = StallPipeline(m, self.i, self.o, self.latency)
        frag = self.i.payload
        addr0 = Cat(frag.x[:p.x_bits], frag.y[:p.y_bits])
        m.d.comb += [self.depth_read.addr.eq(addr0), self.depth_read.en.eq(pipe.en)]
        # 1: the stored depth arrives; compare, and write as the fragment moves on
        f1 = pipe.reg(frag, name="frag1")
        addr1 = pipe.reg(addr0, name="addr1")
        passed1 = f1.depth < self.depth_read.data
        write = pipe.en & pipe.valid[0] & passed1
        m.d.comb += [
            self.depth_write.addr.eq(addr1),
            self.depth_write.data.eq(f1.depth),
            self.depth_write.en.eq(write),
            self.color_write.addr.eq(addr1),
            self.color_write.data.eq(Cat(f1.red, f1.green, f1.blue)),
            self.color_write.en.eq(write),
        ]
        # 2: report
        f2 = pipe.reg(f1, name="frag2")
        passed2 = pipe.reg(passed1, name="passed2")
        out = self.o.payload
        m.d.comb += [getattr(out, k).eq(getattr(f2, k)) for k in
                     ("x", "y", "depth", "red", "green", "blue")]
        m.d.comb += out.passed.eq(passed2)
        return m
