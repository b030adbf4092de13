"""Reflected-ray unit: R = 2 N (N.E) - (N.N) E, exact, then block floating point."""

from amaranth.hdl import Cat, Const, Module, Mux, Signal, signed, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from hdl.pipeline import StallPipeline
from model.reflect import INPUT_FIELDS, ReflectParams

__all__ = ["REFLECT_LATENCY", "ReflectedRay"]

#: Clocks from (N, E) to (r, exp, zero).
REFLECT_LATENCY = 11


class ReflectedRay(wiring.Component):
    """Reflected ray ``R = 2 N (N.E) - (N.N) E ~= (rx, ry, rz) * 2**exp`` (eq. 3-4).

    The contract, the width growth and the error are documented in ``model/reflect.py``;
    the model there is bit-exact to this unit. In short: every product and sum is exact
    integer arithmetic on the input codes, and the one rounding is the final block
    floating-point scaling, r_i = round_shift(R_i, exp) with
    exp = max(0, bit_length(max_i |R_i|) - (out_width - 2)), ties away from zero.

    Parameters
    ----------
    width : int
        Bits w of every component of N and E, in [4, 17] (default 16, ``VECTOR``).
    out_width : int
        Bits of each output mantissa, in [8, 18] (default 18, ``RAY_MANT``).

    Members
    -------
    i : ``In(stream.Signature(StructLayout({"nx", "ny", "nz", "ex", "ey", "ez":
        signed(width)})))``
        N (the normal after bump) and E (the eye vector), integer codes; S1.14 at the
        default width, but the unit is scale-free and needs no normalised input. Every
        code of the format is legal, the most negative included (nothing overflows).
    o : ``Out(stream.Signature(StructLayout({"rx", "ry", "rz": signed(out_width),
        "exp": unsigned(exp_bits), "zero": unsigned(1)})))``
        Mantissas with |r_i| <= 2**(out_width-2); the largest is at least
        2**(out_width-3) whenever exp > 0. ``exp`` in [0, 3w - out_width + 2] (6 bits at
        the defaults: up to 32). ``zero`` is set exactly when R = 0 (N = 0 or E = 0),
        with r = 0 and exp = 0.

    Pipeline (one wide add, multiply, leading-one step or shift per stage, for a
    200 MHz ECP5 target; widths at w = 16)::

        1  input register
        2  n_i*e_i (signed 2w = 32), n_i^2 (unsigned 2w-1 = 31)           6 DSP
           (``pipe.mul``: the operand registers are stage 1, the product stage 2;
           on ECP5 the DSP's input and output registers)
        3  n_x e_x + n_y e_y (33 signed), n_x^2 + n_y^2 (32 unsigned)
        4  d = N.E (signed 2w+1 = 33), nn = N.N (unsigned 2w = 32): these sums are
           the operand registers of stage 5's products (on ECP5 the DSP's own)
        5  limb products n_i*d_lo, n_i*d_hi, e_i*nn_lo, e_i*nn_hi         12 DSP
           (d_lo, nn_lo: d[16:0], nn[16:0] unsigned; d_hi = d[32:17] signed,
           nn_hi = nn[31:17] unsigned; a limb is the whole value when it fits 18 bits)
        6  per limb weight: hi_i = 2 n_i d_hi - e_i nn_hi, lo_i = 2 n_i d_lo - e_i nn_lo,
           and their negations alongside
        7  |R_i| (unsigned 3w = 48) and sign: R_i = hi_i * 2**17 + lo_i and -R_i (signed
           3w+1 = 49, exact: |R_i| < 2**(3w)) side by side, the sign of R_i picks
        8  A = |Rx| | |Ry| | |Rz| in groups g of 4 bits from bit out_width-2 up:
           whether each holds a one, and f in 1..4 of its highest one
        9  exp = 4g + f of the highest such group (0 if none), zero flag; 2 |R_i|
           shifted right by 4g
       10  u_i = floor(2 |R_i| / 2**exp), unsigned out_width-1 bits: the shift by f
       11  r_i = +-round(u_i / 2): ((u_i or ~u_i) + 1) >> 1, ties away from zero

    Latency 11 clocks at every width; throughput one result per clock when ``o`` is not
    stalled. Resources at the defaults: 18 multipliers (listed by
    ``ReflectParams.multipliers``: 6 x 16x16 signed, 3 x 16x17 and 3 x 16x16 for n_i d,
    3 x 16x17 and 3 x 16x15 for e_i nn), no ROM, twelve 35-bit subtractors, six 49-bit
    adders, a 48-bit leading-one detector in two steps and three 21-bit shifters by
    0..32 in two steps.
    """

    latency = REFLECT_LATENCY

    def __init__(self, *, width=16, out_width=18):
        self.params = ReflectParams(width=width, out_width=out_width)
        p = self.params
        self.input_layout = data.StructLayout({k: signed(p.width) for k in INPUT_FIELDS})
        self.output_layout = data.StructLayout({
            "rx": signed(p.out_width),
            "ry": signed(p.out_width),
            "rz": signed(p.out_width),
            "exp": unsigned(p.exp_bits),
            "zero": unsigned(1),
        })
        super().__init__({
            "i": In(stream.Signature(self.input_layout)),
            "o": Out(stream.Signature(self.output_layout)),
        })

    def elaborate(self, platform):
        m = Module()
        p = self.params
        ow = p.out_width
        pipe = StallPipeline(m, self.i, self.o, self.latency, platform=platform)
        reg = pipe.reg
        axes = "xyz"
        n0 = [self.i.payload[f"n{a}"] for a in axes]
        e0 = [self.i.payload[f"e{a}"] for a in axes]

        # 1: input register
        n1 = [reg(n, name=f"n{a}1") for a, n in zip(axes, n0, strict=True)]
        e1 = [reg(e, name=f"e{a}1") for a, e in zip(axes, e0, strict=True)]

        # 2: first products of the stage-1 registers (pipe.mul registers its operands
        # itself: on ECP5 in the DSP); (-2**(w-1))**2 = 2**(2w-2) still fits signed 2w,
        # and a square is never negative, so unsigned 2w-1 bits hold it exactly
        ne2 = [pipe.mul(n, e, name=f"ne{a}2", shape=signed(p.prod_bits))
               for a, n, e in zip(axes, n0, e0, strict=True)]
        nn2 = [pipe.mul(n, n, name=f"nn{a}2", shape=unsigned(p.sq_bits))
               for a, n in zip(axes, n0, strict=True)]
        n2 = [reg(n, name=f"n{a}2") for a, n in zip(axes, n1, strict=True)]
        e2 = [reg(e, name=f"e{a}2") for a, e in zip(axes, e1, strict=True)]

        # 3, 4: the dot products, one adder level per stage (ECP5 has no 3-input adder)
        d3 = reg(ne2[0] + ne2[1], name="d3", shape=signed(p.d_bits))
        nn3 = reg(nn2[0] + nn2[1], name="nn3", shape=unsigned(p.nn_bits))
        nez3 = reg(ne2[2], name="nez3")
        nnz3 = reg(nn2[2], name="nnz3")
        n3 = [reg(n, name=f"n{a}3") for a, n in zip(axes, n2, strict=True)]
        e3 = [reg(e, name=f"e{a}3") for a, e in zip(axes, e2, strict=True)]
        # |d| <= 3 * 2**(2w-2) < 2**(2w), nn <= 3 * 2**(2w-2): the shapes are exact.
        # The stage-4 sums are the operands of the stage-5 products, so their registers
        # are the multipliers' operand registers (pipe.mul): the adders feed the DSPs.
        d4 = Signal(signed(p.d_bits), name="d4")
        nn4 = Signal(unsigned(p.nn_bits), name="nn4")
        m.d.comb += [d4.eq(d3 + nez3), nn4.eq(nn3 + nnz3)]

        def limb(value, lsb, bits, is_signed):
            part = value[lsb:lsb + bits]
            return part.as_signed() if is_signed else part

        # 5: second products, one per limb of d and of nn (every operand <= 18 bits)
        nd5 = [{lsb: pipe.mul(n, limb(d4, lsb, bits, sg), name=f"nd{a}_{lsb}_5")
                for lsb, bits, sg in p.d_limbs} for a, n in zip(axes, n3, strict=True)]
        en5 = [{lsb: pipe.mul(e, limb(nn4, lsb, bits, sg), name=f"en{a}_{lsb}_5")
                for lsb, bits, sg in p.nn_limbs} for a, e in zip(axes, e3, strict=True)]

        # 6: 2 n_i d - nn e_i, limb weight by limb weight (short adds, no wide carry
        # yet), and its negation alongside, so that stage 7 has |R_i| without a second
        # carry chain after the first
        weights = sorted({lsb for lsb, _, _ in p.d_limbs + p.nn_limbs})
        part6, npart6 = [], []
        for a, nd, en in zip(axes, nd5, en5, strict=True):
            parts, nparts = {}, {}
            for lsb in weights:
                plus, minus = Const(0, 1), Const(0, 1)
                if lsb in nd:
                    plus = nd[lsb] << 1
                if lsb in en:
                    minus = en[lsb]
                parts[lsb] = reg(plus - minus, name=f"part{a}_{lsb}_6")
                nparts[lsb] = reg(minus - plus, name=f"npart{a}_{lsb}_6")
            part6.append(parts)
            npart6.append(nparts)

        # 7: exact R_i and -R_i side by side (|R_i| <= |N|^2 |E| < 2**(3w), so signed
        # 3w+1 bits lose nothing); the sign of R_i picks the magnitude (rounding the
        # magnitude keeps the result symmetric)
        def weigh(parts):
            return sum((parts[lsb] << lsb for lsb in weights[1:]), parts[weights[0]])

        mag7, neg7 = [], []
        for a, parts, nparts in zip(axes, part6, npart6, strict=True):
            r = Signal(signed(p.r_bits), name=f"r{a}7")
            nr = Signal(signed(p.r_bits), name=f"nr{a}7")
            m.d.comb += [r.eq(weigh(parts)), nr.eq(weigh(nparts))]
            mag7.append(reg(Mux(r < 0, nr, r), name=f"mag{a}7", shape=unsigned(p.mag_bits)))
            neg7.append(reg(r < 0, name=f"neg{a}7"))

        # 8, 9: exp = max(0, bit_length(A) - (ow - 2)); the OR of the magnitudes has the
        # same leading one as A = max |R_i|. Split over two stages: at 8, per group g of
        # 4 bits from keep_bits up, whether it holds a one, and the exp its highest one
        # gives, 4g + f with f in 1..4; at 9, exp and f of the highest group holding a
        # one (0 and 0 if none).
        any_bits = mag7[0] | mag7[1] | mag7[2]
        groups = []
        for lo in range(p.keep_bits, p.mag_bits, 4):
            hi = min(lo + 4, p.mag_bits)
            g = len(groups)
            fine = Signal(3, name=f"fine_g{g}")
            m.d.comb += fine.eq(0)
            for k in range(lo, hi):  # later assignments win: the highest one
                with m.If(any_bits[k]):
                    m.d.comb += fine.eq(k + 1 - lo)
            groups.append((reg(any_bits[lo:hi] != 0, name=f"any_g{g}_8"),
                           reg(fine, name=f"fine_g{g}_8")))
        low8 = reg(any_bits[:p.keep_bits] != 0, name="low8")
        mag8 = [reg(v, name=f"mag{a}8") for a, v in zip(axes, mag7, strict=True)]
        neg8 = [reg(v, name=f"neg{a}8") for a, v in zip(axes, neg7, strict=True)]

        # 9, 10: u_i = floor(2 |R_i| / 2**exp), one bit more than kept, for the rounding
        # (2 |R_i| / 2**exp < 2**(ow-1)): at 9 shifted by 4g (the group, from the
        # stage-8 flags alone, so in parallel with exp), at 10 by the f left (0..4)
        exp = Signal(unsigned(p.exp_bits), name="exp8")
        fine = Signal(3, name="fine8")
        coarse = [Signal(ow - 1 + 4, name=f"coarse{a}8") for a in axes]
        m.d.comb += [exp.eq(0), fine.eq(0)]
        m.d.comb += [c.eq(v << 1) for c, v in zip(coarse, mag8, strict=True)]
        for g, (flag, f) in enumerate(groups):  # later assignments win: the highest group
            with m.If(flag):
                m.d.comb += [exp.eq(4 * g + f), fine.eq(f)]
                m.d.comb += [c.eq((v << 1) >> (4 * g)) for c, v in zip(coarse, mag8,
                                                                        strict=True)]
        exp9 = reg(exp, name="exp9")
        fine9 = reg(fine, name="fine9")
        zero9 = reg(~(low8 | Cat(flag for flag, _ in groups).any()), name="zero9")
        coarse9 = [reg(c, name=f"coarse{a}9") for a, c in zip(axes, coarse, strict=True)]
        neg9 = [reg(v, name=f"neg{a}9") for a, v in zip(axes, neg8, strict=True)]

        u10 = [reg((c >> fine9)[:ow - 1], name=f"u{a}10", shape=unsigned(ow - 1))
               for a, c in zip(axes, coarse9, strict=True)]
        neg10 = [reg(v, name=f"neg{a}10") for a, v in zip(axes, neg9, strict=True)]
        exp10, zero10 = reg(exp9, name="exp10"), reg(zero9, name="zero10")

        # 11: +(u + 1) >> 1 = round half up of u/2; for negative values
        # (~u + 1) >> 1 = (-u) >> 1 = -((u + 1) >> 1): one adder gives both signs.
        # |r_i| <= 2**(ow-2) fits signed ow bits.
        out = {}
        for a, u, neg in zip(axes, u10, neg10, strict=True):
            us = Cat(u, Const(0, 1)).as_signed()
            v = Mux(neg, ~us, us)
            out[f"r{a}"] = reg((v + 1) >> 1, name=f"r{a}11", shape=signed(ow))
        exp11, zero11 = reg(exp10, name="exp11"), reg(zero10, name="zero11")

        m.d.comb += [self.o.payload[k].eq(v) for k, v in out.items()]
        m.d.comb += [self.o.payload.exp.eq(exp11), self.o.payload.zero.eq(zero11)]
        return m
