"""Reciprocal divider: 1/Q by normalisation, a segment table and one multiply."""

from amaranth.hdl import Cat, Const, Module, Mux, Signal, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from hdl.pipeline import StallPipeline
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


#: log2 of the group :func:`coarse_shift` counts in: it shifts by a multiple of 8, so
#: the next stage shifts by ``lz % 8``, the count's low COARSE_GROUP_BITS bits.
COARSE_GROUP_BITS = 3


def coarse_shift_groups(m, value, *, name: str) -> tuple[Signal, Signal]:
    """Combinational ``(value << 8 g, g)``: g the number of ``value``'s all-zero 8-bit
    groups counted from the top (the last group may be shorter), i.e. the leading-zero
    count rounded down to a multiple of 8, over 8, found in parallel with it, so that
    the next stage shifts by ``lz % 8`` only, one 8:1 multiplexer level. For
    ``value = 0`` the shifted value is 0 and g the last group's index."""
    width = len(value)
    step = 1 << COARSE_GROUP_BITS
    tops = range(width, 0, -step)
    coarse = Signal(width, name=name)
    groups = Signal(range(len(tops)), name=f"{name}_groups")
    m.d.comb += [coarse.eq(0), groups.eq(len(tops) - 1)]
    for k in reversed(range(len(tops))):  # later assignments win: the highest group
        with m.If(value[max(tops[k] - step, 0):tops[k]] != 0):
            m.d.comb += [coarse.eq(value << (step * k)), groups.eq(k)]
    return coarse, groups


def coarse_shift(m, value, *, name: str) -> Signal:
    """The shifted value of :func:`coarse_shift_groups`."""
    return coarse_shift_groups(m, value, name=name)[0]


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

    Pipeline (:func:`reciprocal_stages`)::

        1  lz = leading zeros of Q; Q shifted by 8 * (lz // 8) (from which 8-bit groups
           are zero, alongside the count); zero flag
        2  f = the normalised fraction: the shift by lz % 8; its top K bits are the
           table's address register
        3  (c0, c1) = table[f >> D] (``pipe.rom``: on ECP5 the DP16KD's output register)
        4  c1 and dx = f mod 2**D: the multiplier's operand registers
        5  c1 * dx (``pipe.mul``; on ECP5 both registers are the DSP's); c0 + half an
           output ulp; W - lz and W - lz - 1
        6  y = c0 - round(c1 dx / 2**D), rounded to F bits, in one carry chain; the
           carry to 2.0 picks the mantissa and the shift

    Latency 6 clocks; throughput one result per clock when ``o`` is not stalled.
    Resources at the defaults: one 14x14 unsigned multiplier, one 512 x 38-bit ROM
    (19,456 bits; its 36 bits that vary fill one DP16KD), a 24-bit leading-zero counter
    and barrel shifter (a coarse and a fine step).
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
        pipe = StallPipeline(m, self.i, self.o, self.latency, platform=platform)
        mant, shift, zero = reciprocal_stages(m, pipe, self.i.payload.q, self.params)
        m.d.comb += [self.o.payload.mant.eq(mant), self.o.payload.shift.eq(shift),
                     self.o.payload.zero.eq(zero)]
        return m


def reciprocal_stages(m, pipe: StallPipeline, q, p: ReciprocalParams, *, prefix="recip",
                      normalized=False):
    """The divider's datapath inside another unit's pipeline.

    Takes ``q`` at stage 0 and returns the registered ``(mant, shift, zero)`` of stage
    ``RECIPROCAL_LATENCY``; the caller delays its side data by the same count with
    ``pipe.delay``. The table is ``pipe.rom(..., name=prefix + "_table")`` and the
    product ``pipe.mul(..., name=prefix + "_prod5")``: ECP5 primitives when ``pipe`` was
    built with an ECP5 platform (``hdl/ecp5.py``), otherwise their behavioural twins.

    ``normalized``: the caller guarantees that q has its top bit set or is 0. Then the
    leading-zero count and the shifts are left out, the same results: lz is 0 for such
    a q, and for q = 0 the zero flag decides ``mant`` and ``shift`` alone.
    """
    F, G, D, W = p.out_frac, p.table_frac, p.dx_bits, p.width
    if len(q) != W:
        raise ValueError(f"q is {len(q)} bits, the divider was built for {W}")

    def reg(value, name, shape=None):
        return pipe.reg(value, name=f"{prefix}_{name}", shape=shape)

    # 1: leading zeros, and the shift by their multiple of 8 (from which 8-bit groups,
    # counted from the top, are all zero: in parallel with the count), so that stage 2
    # only shifts by lz % 8 (one 8:1 multiplexer level) into the table's address
    if normalized:
        lz1 = Const(0, range(W + 1))
    else:
        lz1 = reg(leading_zeros(m, q, name=f"{prefix}_lz0"), "lz1")
    zero1 = reg(q == 0, "zero1")
    qc1 = reg(q if normalized else coarse_shift(m, q, name=f"{prefix}_coarse0"), "qc1")
    # 2: normalise; the leading one is dropped, M = width-1 fraction bits remain
    fn = Signal(p.mant_frac, name=f"{prefix}_fn")
    m.d.comb += fn.eq((qc1 << lz1[:COARSE_GROUP_BITS])[:p.mant_frac])
    f2 = reg(fn, "f2")
    lz2, zero2 = reg(lz1, "lz2"), reg(zero1, "zero2")
    # 3: segment table, addressed by the top K bits of the normalised value: its address
    # register holds them at 2 (as f2 does), its data register is stage 3 (on ECP5 the
    # block RAM's own output register, pipe.rom)
    c0, c1 = p.table
    tab3 = pipe.rom([int(a) | int(b) << p.c0_bits for a, b in zip(c0, c1, strict=True)],
                    fn[D:], name=f"{prefix}_table",
                    shape=data.StructLayout({"c0": unsigned(p.c0_bits),
                                             "c1": unsigned(p.c1_bits)}))
    dx3 = reg(f2[:D], "dx3")
    lz3, zero3 = reg(lz2, "lz3"), reg(zero2, "zero3")
    # 4, 5: slope times position in the segment: the operands registered at 4, the
    # product at 5 (on ECP5 both in the DSP, pipe.mul)
    prod5 = pipe.mul(tab3.c1, dx3, name=f"{prefix}_prod5")
    c0_4 = reg(tab3.c0, "c0_4")
    lz4, zero4 = reg(lz3, "lz4"), reg(zero3, "zero4")
    # c0 plus the rounding half of step 6 (c0 < 2**(G+1), so c0_bits still hold it), and
    # the two shifts step 6 picks from: no adder after the final carry chain
    drop = G - F
    c0h5 = reg(c0_4 + (1 << (drop - 1)), "c0h5", unsigned(p.c0_bits))
    wl5 = reg(W - lz4, "wl5", unsigned(p.shift_bits))
    wl1_5 = reg(W - lz4 - 1, "wl1_5", unsigned(p.shift_bits))
    zero5 = reg(zero4, "zero5")
    # 6: y = c0 - round(c1 * t) at G fraction bits, then round to F bits, in one carry
    # chain: with the rounding of the product, round(prod / 2**D) = (prod >> D) +
    # prod[D-1], so y + half = c0h - (prod >> D) - prod[D-1]
    # = (2 c0h - prod[D-1:]) >> 1 (the low bit borrows exactly prod[D-1]). Its low
    # c0_bits bits are those of (y mod 2**c0_bits) + half, as before the merge (and
    # y + half is in [0, 2**c0_bits): c1 * t <= c1 < c0 < 2**(G+1)).
    if D:
        s6 = (Cat(Const(0, 1), c0h5) - prod5[D - 1:])[1:p.c0_bits + 1]
    else:
        s6 = (c0h5 - prod5)[:p.c0_bits]
    r = Signal(F + 2, name=f"{prefix}_r")
    m.d.comb += r.eq(s6[drop:])
    carry = r[F + 1]  # 2.0 becomes 1.0 one binade up
    mant = Mux(zero5, (1 << (F + 1)) - 1, Mux(carry, 1 << F, r[:F + 1]))
    shift = Mux(zero5, 0, Mux(carry, wl1_5, wl5))
    return (reg(mant, "mant6", unsigned(F + 1)), reg(shift, "shift6", unsigned(p.shift_bits)),
            reg(zero5, "zero6"))
