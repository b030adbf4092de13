"""Reciprocal divider: 1/Q by normalisation, a segment table and one multiply."""

from amaranth.hdl import Module, Mux, Signal, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from hdl.pipeline import StallPipeline, dsp_mul
from model.reciprocal import ReciprocalParams

__all__ = ["RECIPROCAL_LATENCY", "Reciprocal", "leading_zeros", "reciprocal_stages"]

#: Clocks from ``q`` to ``(mant, shift, zero)`` in :func:`reciprocal_stages`.
RECIPROCAL_LATENCY = 6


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

    latency = RECIPROCAL_LATENCY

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
        m = Module()
        pipe = StallPipeline(m, self.i, self.o, self.latency)
        mant, shift, zero = reciprocal_stages(m, pipe, self.i.payload.q, self.params)
        m.d.comb += [self.o.payload.mant.eq(mant), self.o.payload.shift.eq(shift),
                     self.o.payload.zero.eq(zero)]
        return m


def reciprocal_stages(m, pipe: StallPipeline, q, p: ReciprocalParams, *, prefix="recip"):
    """The divider's datapath inside another unit's pipeline.

    Takes ``q`` at stage 0 and returns the registered ``(mant, shift, zero)`` of stage
    ``RECIPROCAL_LATENCY``; the caller delays its side data by the same count with
    ``pipe.delay``. The table is added as ``m.submodules[prefix + "_table"]``.
    """
    F, G, D, W = p.out_frac, p.table_frac, p.dx_bits, p.width
    if len(q) != W:
        raise ValueError(f"q is {len(q)} bits, the divider was built for {W}")

    def reg(value, name, shape=None):
        return pipe.reg(value, name=f"{prefix}_{name}", shape=shape)

    # 1: leading zeros
    q1 = reg(q, "q1")
    lz1 = reg(leading_zeros(m, q, name=f"{prefix}_lz0"), "lz1")
    zero1 = reg(q == 0, "zero1")
    # 2: normalise; the leading one is dropped, M = width-1 fraction bits remain
    f2 = reg((q1 << lz1)[:p.mant_frac], "f2")
    lz2, zero2 = reg(lz1, "lz2"), reg(zero1, "zero2")
    # 3: segment table (the read port's own register is this stage)
    c0, c1 = p.table
    table = Memory(
        shape=data.StructLayout({"c0": unsigned(p.c0_bits), "c1": unsigned(p.c1_bits)}),
        depth=len(c0),
        init=[{"c0": int(a), "c1": int(b)} for a, b in zip(c0, c1, strict=True)])
    m.submodules[f"{prefix}_table"] = table
    rd = table.read_port(domain="sync")
    m.d.comb += [rd.addr.eq(f2[D:]), rd.en.eq(pipe.en)]
    dx3 = reg(f2[:D], "dx3")
    lz3, zero3 = reg(lz2, "lz3"), reg(zero2, "zero3")
    # 4: slope times position in the segment
    prod4 = reg(dsp_mul(rd.data.c1, dx3), "prod4")
    c0_4 = reg(rd.data.c0, "c0_4")
    lz4, zero4 = reg(lz3, "lz4"), reg(zero3, "zero4")
    # 5: y = c0 - c1 * t, at G fraction bits
    prod_g = (prod4 + (1 << (D - 1))) >> D if D else prod4
    y5 = reg((c0_4 - prod_g)[:p.c0_bits], "y5")
    lz5, zero5 = reg(lz4, "lz5"), reg(zero4, "zero5")
    # 6: round to F bits; 2.0 becomes 1.0 one binade up
    drop = G - F
    r = Signal(F + 2, name=f"{prefix}_r")
    m.d.comb += r.eq((y5 + (1 << (drop - 1))) >> drop)
    carry = r[F + 1]
    mant = Mux(zero5, (1 << (F + 1)) - 1, Mux(carry, 1 << F, r[:F + 1]))
    shift = Mux(zero5, 0, W - lz5 - carry)
    return (reg(mant, "mant6", unsigned(F + 1)), reg(shift, "shift6", unsigned(p.shift_bits)),
            reg(zero5, "zero6"))
