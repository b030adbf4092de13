"""Reciprocal divider: 1/Q by normalisation, a segment table and one multiply."""

from amaranth.hdl import Module, Mux, Signal, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from hdl.pipeline import StallPipeline, dsp_mul
from model.reciprocal import ReciprocalParams

__all__ = ["Reciprocal", "leading_zeros"]


def leading_zeros(m, value, *, name: str) -> Signal:
    """Combinational count of leading zeros of ``value`` (its width when zero)."""
    width = len(value)
    lz = Signal(range(width + 1), name=name)
    m.d.comb += lz.eq(width)
    for k in range(width):  # later assignments win: the highest set bit decides
        with m.If(value[k]):
            m.d.comb += lz.eq(width - 1 - k)
    return lz


class Reciprocal(wiring.Component):
    """Reciprocal divider, ``1/Q ~= mant * 2**-F * 2**-shift``.

    The formats, the algorithm and the measured error are documented in
    ``model/reciprocal.py``, which also computes the segment table this unit holds in ROM.

    Parameters
    ----------
    width, out_frac, index_bits, guard_bits : int
        See :class:`model.reciprocal.ReciprocalParams` (defaults 24, 17, 9, 5).

    Members
    -------
    i : ``In(stream.Signature(StructLayout({"q": unsigned(width)})))``
        Q, an unsigned integer code.
    o : ``Out(stream.Signature(StructLayout({"mant": unsigned(F+1), "shift":
        unsigned(bits), "zero": unsigned(1)})))``
        ``mant`` in UQ1.F, in [1, 2); ``shift`` in [0, width]; ``zero`` set for Q = 0,
        with ``mant`` all ones and ``shift`` 0 (the saturated result).

    Latency 6 clocks; throughput one result per clock when ``o`` is not stalled.
    Resources at the defaults: one 14x14 unsigned multiplier, one 512 x 36-bit ROM
    (19,456 bits), a 24-bit leading-zero counter and barrel shifter.
    """

    latency = 6

    def __init__(self, *, width=24, out_frac=17, index_bits=9, guard_bits=5):
        self.params = ReciprocalParams(width=width, out_frac=out_frac,
                                       index_bits=index_bits, guard_bits=guard_bits)
        p = self.params
        self.input_layout = data.StructLayout({"q": unsigned(p.width)})
        self.output_layout = data.StructLayout({
            "mant": unsigned(p.out_frac + 1),
            "shift": unsigned(p.shift_bits),
            "zero": unsigned(1),
        })
        super().__init__({
            "i": In(stream.Signature(self.input_layout)),
            "o": Out(stream.Signature(self.output_layout)),
        })

    def elaborate(self, platform):
        p = self.params
        m = Module()
        pipe = StallPipeline(m, self.i, self.o, self.latency)
        F, G, D, W = p.out_frac, p.table_frac, p.dx_bits, p.width

        # 1: leading zeros
        q1 = pipe.reg(self.i.payload.q, name="q1")
        lz1 = pipe.reg(leading_zeros(m, self.i.payload.q, name="lz0"), name="lz1")
        zero1 = pipe.reg(self.i.payload.q == 0, name="zero1")
        # 2: normalise; the leading one is dropped, M = width-1 fraction bits remain
        f2 = pipe.reg((q1 << lz1)[:p.mant_frac], name="f2")
        lz2, zero2 = pipe.reg(lz1, name="lz2"), pipe.reg(zero1, name="zero2")
        # 3: segment table (the read port's own register is this stage)
        c0, c1 = p.table
        m.submodules.table = table = Memory(
            shape=data.StructLayout({"c0": unsigned(p.c0_bits), "c1": unsigned(p.c1_bits)}),
            depth=len(c0),
            init=[{"c0": int(a), "c1": int(b)} for a, b in zip(c0, c1)])
        rd = table.read_port(domain="sync")
        m.d.comb += [rd.addr.eq(f2[D:]), rd.en.eq(pipe.en)]
        dx3 = pipe.reg(f2[:D], name="dx3")
        lz3, zero3 = pipe.reg(lz2, name="lz3"), pipe.reg(zero2, name="zero3")
        # 4: slope times position in the segment
        prod4 = pipe.reg(dsp_mul(rd.data.c1, dx3), name="prod4")
        c0_4 = pipe.reg(rd.data.c0, name="c0_4")
        lz4, zero4 = pipe.reg(lz3, name="lz4"), pipe.reg(zero3, name="zero4")
        # 5: y = c0 - c1 * t, at G fraction bits
        prod_g = (prod4 + (1 << (D - 1))) >> D if D else prod4
        y5 = pipe.reg((c0_4 - prod_g)[:p.c0_bits], name="y5")
        lz5, zero5 = pipe.reg(lz4, name="lz5"), pipe.reg(zero4, name="zero5")
        # 6: round to F bits; 2.0 becomes 1.0 one binade up
        drop = G - F
        r = Signal(F + 2, name="r")
        m.d.comb += r.eq((y5 + (1 << (drop - 1))) >> drop)
        carry = r[F + 1]
        mant = Mux(zero5, (1 << (F + 1)) - 1, Mux(carry, 1 << F, r[:F + 1]))
        shift = Mux(zero5, 0, W - lz5 - carry)
        out = self.o.payload
        mant6 = pipe.reg(mant, name="mant6", shape=unsigned(F + 1))
        shift6 = pipe.reg(shift, name="shift6", shape=unsigned(p.shift_bits))
        zero6 = pipe.reg(zero5, name="zero6")
        m.d.comb += [out.mant.eq(mant6), out.shift.eq(shift6), out.zero.eq(zero6)]
        return m
