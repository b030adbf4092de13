"""Reflected-ray unit: R = 2 N (N.E) - (N.N) E, exact, then block floating point."""

from amaranth.hdl import Cat, Const, Module, Mux, Signal, signed, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from hdl.pipeline import StallPipeline, dsp_mul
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

    Pipeline (one wide add, multiply, leading-one detect or shift per stage, for a
    200 MHz ECP5 target; widths at w = 16)::

        1  input register
        2  n_i*e_i (signed 2w = 32), n_i^2 (unsigned 2w-1 = 31)           6 DSP
        3  n_x e_x + n_y e_y (33 signed), n_x^2 + n_y^2 (32 unsigned)
        4  d = N.E (signed 2w+1 = 33), nn = N.N (unsigned 2w = 32)
        5  limb products n_i*d_lo, n_i*d_hi, e_i*nn_lo, e_i*nn_hi         12 DSP
           (d_lo, nn_lo: d[16:0], nn[16:0] unsigned; d_hi = d[32:17] signed,
           nn_hi = nn[31:17] unsigned; a limb is the whole value when it fits 18 bits)
        6  per limb weight: hi_i = 2 n_i d_hi - e_i nn_hi, lo_i = 2 n_i d_lo - e_i nn_lo
        7  R_i = hi_i * 2**17 + lo_i, exact, signed 3w+1 = 49 (|R_i| < 2**(3w))
        8  |R_i| (unsigned 3w = 48) and sign
        9  exp from the leading one of |Rx| | |Ry| | |Rz|; zero flag
       10  u_i = floor(2 |R_i| / 2**exp), unsigned out_width-1 bits (barrel shift)
       11  r_i = +-round(u_i / 2): ((u_i or ~u_i) + 1) >> 1, ties away from zero

    Latency 11 clocks at every width; throughput one result per clock when ``o`` is not
    stalled. Resources at the defaults: 18 multipliers (listed by
    ``ReflectParams.multipliers``: 6 x 16x16 signed, 3 x 16x17 and 3 x 16x16 for n_i d,
    3 x 16x17 and 3 x 16x15 for e_i nn), no ROM, a 48-bit leading-one detector and three
    49-bit by 0..32 barrel shifters.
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
        pipe = StallPipeline(m, self.i, self.o, self.latency)
        reg = pipe.reg
        axes = "xyz"

        # 1: input register
        n1 = [reg(self.i.payload[f"n{a}"], name=f"n{a}1") for a in axes]
        e1 = [reg(self.i.payload[f"e{a}"], name=f"e{a}1") for a in axes]

        # 2: first products; (-2**(w-1))**2 = 2**(2w-2) still fits signed 2w, and a
        # square is never negative, so unsigned 2w-1 bits hold it exactly
        ne2 = [reg(dsp_mul(n, e), name=f"ne{a}2", shape=signed(p.prod_bits))
               for a, n, e in zip(axes, n1, e1, strict=True)]
        nn2 = [reg(dsp_mul(n, n), name=f"nn{a}2", shape=unsigned(p.sq_bits))
               for a, n in zip(axes, n1, strict=True)]
        n2 = [reg(n, name=f"n{a}2") for a, n in zip(axes, n1, strict=True)]
        e2 = [reg(e, name=f"e{a}2") for a, e in zip(axes, e1, strict=True)]

        # 3, 4: the dot products, one adder level per stage (ECP5 has no 3-input adder)
        d3 = reg(ne2[0] + ne2[1], name="d3", shape=signed(p.d_bits))
        nn3 = reg(nn2[0] + nn2[1], name="nn3", shape=unsigned(p.nn_bits))
        nez3 = reg(ne2[2], name="nez3")
        nnz3 = reg(nn2[2], name="nnz3")
        # |d| <= 3 * 2**(2w-2) < 2**(2w), nn <= 3 * 2**(2w-2): the shapes are exact
        d4 = reg(d3 + nez3, name="d4", shape=signed(p.d_bits))
        nn4 = reg(nn3 + nnz3, name="nn4", shape=unsigned(p.nn_bits))
        n4 = [pipe.delay(n, 2, name=f"n{a}") for a, n in zip(axes, n2, strict=True)]
        e4 = [pipe.delay(e, 2, name=f"e{a}") for a, e in zip(axes, e2, strict=True)]

        def limb(value, lsb, bits, is_signed):
            part = value[lsb:lsb + bits]
            return part.as_signed() if is_signed else part

        # 5: second products, one per limb of d and of nn (every operand <= 18 bits)
        nd5 = [{lsb: reg(dsp_mul(n, limb(d4, lsb, bits, sg)), name=f"nd{a}_{lsb}_5")
                for lsb, bits, sg in p.d_limbs} for a, n in zip(axes, n4, strict=True)]
        en5 = [{lsb: reg(dsp_mul(e, limb(nn4, lsb, bits, sg)), name=f"en{a}_{lsb}_5")
                for lsb, bits, sg in p.nn_limbs} for a, e in zip(axes, e4, strict=True)]

        # 6: 2 n_i d - nn e_i, limb weight by limb weight (short adds, no wide carry yet)
        weights = sorted({lsb for lsb, _, _ in p.d_limbs + p.nn_limbs})
        part6 = []
        for a, nd, en in zip(axes, nd5, en5, strict=True):
            parts = {}
            for lsb in weights:
                term = Const(0, 1)
                if lsb in nd:
                    term = nd[lsb] << 1
                if lsb in en:
                    term = term - en[lsb]
                parts[lsb] = reg(term, name=f"part{a}_{lsb}_6")
            part6.append(parts)

        # 7: exact R_i; |R_i| <= |N|^2 |E| < 2**(3w), so signed 3w+1 bits lose nothing
        r7 = []
        for a, parts in zip(axes, part6, strict=True):
            total = sum((parts[lsb] << lsb for lsb in weights[1:]), parts[weights[0]])
            r7.append(reg(total, name=f"r{a}7", shape=signed(p.r_bits)))

        # 8: magnitude and sign; rounding the magnitude keeps the result symmetric
        mag8 = [reg(Mux(r < 0, -r, r), name=f"mag{a}8", shape=unsigned(p.mag_bits))
                for a, r in zip(axes, r7, strict=True)]
        neg8 = [reg(r < 0, name=f"neg{a}8") for a, r in zip(axes, r7, strict=True)]

        # 9: exp = max(0, bit_length(A) - (ow - 2)); the OR of the magnitudes has the
        # same leading one as A = max |R_i|
        any_bits = mag8[0] | mag8[1] | mag8[2]
        exp = Signal(unsigned(p.exp_bits), name="exp8")
        m.d.comb += exp.eq(0)
        for k in range(p.keep_bits, p.mag_bits):  # later assignments win: highest one
            with m.If(any_bits[k]):
                m.d.comb += exp.eq(k + 1 - p.keep_bits)
        exp9 = reg(exp, name="exp9")
        zero9 = reg(any_bits == 0, name="zero9")
        mag9 = [reg(v, name=f"mag{a}9") for a, v in zip(axes, mag8, strict=True)]
        neg9 = [reg(v, name=f"neg{a}9") for a, v in zip(axes, neg8, strict=True)]

        # 10: one bit more than kept, for the rounding: 2 |R_i| / 2**exp < 2**(ow-1)
        u10 = [reg(((v << 1) >> exp9)[:ow - 1], name=f"u{a}10", shape=unsigned(ow - 1))
               for a, v in zip(axes, mag9, strict=True)]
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
