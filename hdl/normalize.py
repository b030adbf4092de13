"""Vector normaliser: v/|v| by an exact |v|^2, a reciprocal-square-root table and 3 multiplies."""

from amaranth.hdl import Cat, Const, Module, Mux, Signal, signed, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from hdl.pipeline import StallPipeline
from hdl.reciprocal import COARSE_GROUP_BITS, coarse_shift, leading_zeros
from model.normalize import INPUT_FIELDS, LEN_FRAC, RSQRT_BITS, UNIT_FIELDS, NormalizeParams

__all__ = ["NORMALIZE_LATENCY", "Normalizer", "normalize_stages"]

#: Clocks from (x, y, z) to the unit vector (and the length) in :func:`normalize_stages`.
NORMALIZE_LATENCY = 14


class Normalizer(wiring.Component):
    """Unit vector ``u = v / |v|`` of a signed integer vector, optionally with ``|v|``.

    The contract, the algorithm, the width growth and the error budget are documented
    in ``model/normalize.py``, which also computes the rsqrt table this unit holds in
    ROM; the model there is bit-exact to this unit.

    Parameters
    ----------
    width : int
        Bits w of each signed input component, in [4, 19] (default 16, ``VECTOR``).
    out_frac : int
        Fraction bits OF of the unit vector, S1.OF, in [4, 16] (default 14: ``VECTOR``).
    index_bits : int
        log2 of the rsqrt segments per octave (default 8: 2 x 256 rows).
    guard_bits : int
        Table fraction bits beyond the 18 of the rsqrt code (default 4).
    with_length : bool
        Also output |v| as ``len_mant``, ``len_exp`` (default False).

    Members
    -------
    i : ``In(stream.Signature(StructLayout({"x", "y", "z": signed(width)})))``
        Any codes; only the direction matters (the unit is scale-free).
    o : ``Out(stream.Signature(StructLayout({"ux", "uy", "uz": signed(OF+2), "zero":
        unsigned(1), "clamped": unsigned(1)[, "len_mant": unsigned(18), "len_exp":
        unsigned(k_bits)]})))``
        ``u`` in S1.OF, each component within 1 ulp of the float64 v/|v| (0.56 ulp
        measured at the defaults, 0.76 at OF = 16); u(-v) = -u(v) bit for bit.
        ``zero`` = 1 exactly for v = 0, with u = 0 and a zero length. Out-of-range
        input: the most negative code -2**(w-1) is taken as -(2**(w-1) - 1) and
        ``clamped`` = 1. ``len_mant`` in UQ1.17, in [2**17, 2**18) for v != 0, and
        |v| ~= len_mant * 2**-17 * 2**len_exp (relative error below 2**-16).

    Pipeline (one multiply, wide add, leading-zero count or shift per stage; every
    product ``pipe.mul``, on ECP5 a MULT18X18D with its input and output registers)::

        1  magnitudes a_i = |v_i| (clamped), w-1 bits; signs (the squares' operands)
        2  squares a_i^2                                               3 DSP
        3  ax^2 + ay^2
        4  s = |v|^2, exact, 2w bits
        5  leading zeros of s; s << (lz & ~7)
        6  sn = s << lz; octave hi = lz even; k = (2w-1-lz) >> 1 (and the ROM's
           address register)
        7  read the rsqrt ROM (row = hi, top K bits of sn's fraction; ``pipe.rom``: on
           ECP5 the DP16KD's output register)
        8  c1, dx into the multiplier's registers
        9  c1 * dx                                                     1 DSP
       10  c1 dx in fabric registers (the route out of one DSP, the subtraction and
           the route into the next in one clock were the lighting stage's limit)
       11  Y = (c0 << D) - c1 dx, rounded to UQ0.18 by the shift; clamp (the scale
           products' operand)
       12  a_i * Y (and m1c * Y for the length)                        3 (+1) DSP
       13  shift right by 17 + k - OF (keeps one rounding bit): its multiples of 8
       14  the rest of the shift; round half up on the magnitude, apply the sign

    Latency 14 clocks at every width; throughput one result per clock when ``o`` is
    not stalled. Resources at the defaults: 7 multipliers (8 with the length): 3 x
    15x15 unsigned, one 14x18 unsigned, 3 x 15x18 unsigned (with the length one 18x18
    unsigned); one ROM of 512 x 37 bits (c0 23, c1 14), 18,944 bits; a 32-bit leading
    zero counter and left shifter, three 33-bit right shifters.
    """

    latency = NORMALIZE_LATENCY

    def __init__(self, *, width=16, out_frac=14, index_bits=8, guard_bits=4,
                 with_length=False):
        self.params = NormalizeParams(width=width, out_frac=out_frac, index_bits=index_bits,
                                      guard_bits=guard_bits, with_length=with_length)
        p = self.params
        self.input_layout = data.StructLayout({k: signed(p.width) for k in INPUT_FIELDS})
        fields = {k: signed(p.output_format.width) for k in UNIT_FIELDS}
        fields.update({"zero": unsigned(1), "clamped": unsigned(1)})
        if p.with_length:
            fields.update({"len_mant": unsigned(LEN_FRAC + 1), "len_exp": unsigned(p.k_bits)})
        self.output_layout = data.StructLayout(fields)
        super().__init__({
            "i": In(stream.Signature(self.input_layout)),
            "o": Out(stream.Signature(self.output_layout)),
        })

    def elaborate(self, platform):
        m = Module()
        pipe = StallPipeline(m, self.i, self.o, self.latency, platform=platform)
        res = self._stages(m, pipe)
        for k, u in zip(UNIT_FIELDS, res["u"], strict=True):
            m.d.comb += self.o.payload[k].eq(u)
        m.d.comb += [self.o.payload.zero.eq(res["zero"]),
                     self.o.payload.clamped.eq(res["clamped"])]
        if self.params.with_length:
            m.d.comb += [self.o.payload.len_mant.eq(res["len_mant"]),
                         self.o.payload.len_exp.eq(res["len_exp"])]
        return m


    def _stages(self, m, pipe) -> dict:
        return normalize_stages(m, pipe, [self.i.payload[k] for k in INPUT_FIELDS], self.params)


def normalize_stages(m, pipe, v, p: NormalizeParams, *, prefix="norm",
                     magnitudes=None) -> dict:
    """The normaliser's datapath inside another unit's pipeline.

    Takes the three components ``v`` (signed, ``p.width`` bits) at stage 0 and returns
    the registered results of stage ``NORMALIZE_LATENCY`` as a dict: ``u`` (list of three
    signed(OF+2)), ``zero``, ``clamped``, and with ``p.with_length`` also ``len_mant``,
    ``len_exp`` (|v| ~= len_mant 2**-17 2**len_exp) and ``sq_mant``, ``sq_exp`` (the
    exact |v|^2 truncated: s ~= sq_mant 2**-17 2**sq_exp, sq_mant in [2**17, 2**18), the
    UQ1.17 top bits of s). The table is added as ``m.submodules[prefix + "_table"]``.

    ``magnitudes``: ``(mags, negs)``, the caller's |v_i| (unsigned, at most
    ``p.max_mag``) and v_i < 0, formed at stage 0 in place of ``v`` (``None``), where
    the caller can compute them in the clock that would form v (the lighting stage's
    L = Lpos - P: both differences in parallel, then a choice); ``clamped`` is then 0.
    """
    w, OF, K, D = p.width, p.out_frac, p.index_bits, p.dx_bits
    S, M = p.s_bits, p.mant_frac
    if magnitudes is None and (len(v) != 3 or any(len(c) != w for c in v)):
        raise ValueError(f"v must be three {w}-bit components, not {[len(c) for c in v]}")
    if magnitudes is not None and (v is not None or len(magnitudes) != 2
                                   or any(len(x) != 3 for x in magnitudes)):
        raise ValueError("magnitudes is (mags, negs), three of each, in place of v")

    def reg(value, name, shape=None):
        return pipe.reg(value, name=f"{prefix}_{name}", shape=shape)

    def delay(value, cycles, name):
        return pipe.delay(value, cycles, name=f"{prefix}_{name}")

    axes = "xyz"
    # 1: magnitudes; -2**(w-1) is clamped to -(2**(w-1)-1) so that |v_i| fits w-1 bits
    a1, neg1, mags = [], [], []
    for k, ax in enumerate(axes):
        mag = Signal(unsigned(p.mag_bits), name=f"{prefix}_mag{ax}0")
        if magnitudes is None:
            c = v[k].as_signed()
            m.d.comb += mag.eq(Mux(c == p.input_format.min_code, p.max_mag,
                                   Mux(c < 0, -c, c)))
            neg = c < 0
        else:
            m.d.comb += mag.eq(magnitudes[0][k])
            neg = magnitudes[1][k]
        mags.append(mag)
        a1.append(reg(mag, f"a{ax}1", unsigned(p.mag_bits)))
        neg1.append(reg(neg, f"neg{ax}1"))
    clamped1 = reg(0 if magnitudes is not None else
                   Cat(*(c.as_signed() == p.input_format.min_code for c in v)).any(),
                   "clamped1", unsigned(1))
    # 2: exact squares, (w-1)x(w-1) unsigned -> 2w-2 bits; the operand registers are
    # the multiplier's (a1 is the copy the scale products read)
    sq2 = [pipe.mul(mag, mag, name=f"{prefix}_sq{ax}2", shape=unsigned(p.sq_bits))
           for ax, mag in zip(axes, mags, strict=True)]
    # 3, 4: s = |v|^2 < 3 * 2**(2w-2) < 2**(2w), one adder level per stage
    sxy3 = reg(sq2[0] + sq2[1], "sxy3", unsigned(p.sq_bits + 1))
    sz3 = reg(sq2[2], "sz3")
    s4 = reg(sxy3 + sz3, "s4", unsigned(S))
    # 5: leading zeros (S for s = 0)
    # (and s shifted left by the multiples of 8 of lz, so that stage 6 shifts by
    # lz % 8 only: the whole shift into the table's address register was the lighting
    # stage's limit at 20c8340, seed 1, 7.11 ns from lz5)
    lz5 = reg(leading_zeros(m, s4, name=f"{prefix}_lz4"), "lz5")
    sc5 = reg(coarse_shift(m, s4, name=f"{prefix}_coarse4"), "sc5")
    zero5 = reg(s4 == 0, "zero5")
    # 6: sn has its leading one at bit S-1. b = S - lz; s = ms 4**k with k = (b-1) >> 1,
    # ms in [2, 4) when b is even, i.e. lz even (S is even)
    sn = Signal(unsigned(S), name=f"{prefix}_sn5")
    hi = Signal(name=f"{prefix}_hi5")
    m.d.comb += [sn.eq((sc5 << lz5[:COARSE_GROUP_BITS])[:S]), hi.eq(~lz5[0] & ~zero5)]
    sn6 = reg(sn, "sn6")
    hi6 = reg(hi, "hi6")
    bm1 = Signal(signed(S.bit_length() + 2), name=f"{prefix}_bm1")  # b - 1 = S-1-lz
    m.d.comb += bm1.eq(S - 1 - lz5)
    k6 = reg(Mux(zero5, 0, bm1 >> 1), "k6", unsigned(p.k_bits))
    bs6 = reg(Mux(zero5, 0, bm1), "bs6", unsigned((S - 1).bit_length()))
    zero6 = reg(zero5, "zero6")
    # 7: rsqrt ROM, row = (hi, top K bits of the fraction): the address register is
    # stage 6 (as sn6, hi6), the data register stage 7 (pipe.rom: on ECP5 the block RAM's
    # output register; a read port's data straight out of the DP16KD array, 4.26 ns
    # after the clock, then into the MULT18X18D, was the lighting stage's limit at
    # a6a5595, seed 2). dx = the next D bits; the rest of the fraction is dropped.
    c0, c1 = p.table
    word7 = pipe.rom([int(a) | int(b) << p.c0_bits for a, b in zip(c0, c1, strict=True)],
                     Cat(sn[M - K:M], hi), name=f"{prefix}_table",
                     shape=data.StructLayout({"c0": unsigned(p.c0_bits),
                                              "c1": unsigned(p.c1_bits)}))
    dx7 = reg(sn6[p.drop_bits:p.drop_bits + D], "dx7")
    if S >= LEN_FRAC + 1:
        m1c = sn6[S - LEN_FRAC - 1:]
    else:
        m1c = Cat(Const(0, LEN_FRAC + 1 - S), sn6)
    m1c7 = reg(m1c, "m1c7", unsigned(LEN_FRAC + 1))
    # 8, 9: c1 * dx, (G-K) x D unsigned: the ROM word into the multiplier's registers
    prod9 = pipe.mul(word7.c1, dx7, name=f"{prefix}_prod9")
    # 10: the product in fabric registers, placed by the subtraction
    prod10 = reg(prod9, "prod10")
    c0_10 = delay(word7.c0, 3, "c0")
    # 11: Y = interpolated value at G+D fraction bits >> (G+D-18); c0 carries the
    # rounding constant, so the floor is round to nearest. Y <= 2**18: clamp the one code
    # 2**18 (a test of the bits above 18). Y goes into the scale products' registers.
    # c0 2**D has D low zeros, and Y drops them (y_shift = D + guard bits), so Y is the
    # top of c0 - prod[D:] - (prod's low D bits are not all 0): a chain of c0's width,
    # not c0's + D, the borrow registered a clock ahead from the DSP's output (the whole
    # subtraction into the scale products' DSPs was the lighting stage's limit at
    # 20c8340, seed 2, 7.35 ns)
    assert p.y_shift >= D
    borrow10 = reg(prod9[:D].any(), "borrow10")
    ydiff = Signal(unsigned(p.c0_bits), name=f"{prefix}_ydiff10")  # ((c0 << D) - prod) >> D
    m.d.comb += ydiff.eq(c0_10 - prod10[D:] - borrow10)
    yfull = ydiff[p.y_shift - D:]
    y_in = Signal(unsigned(RSQRT_BITS), name=f"{prefix}_y10")
    m.d.comb += y_in.eq(Mux(yfull[RSQRT_BITS:].any(), (1 << RSQRT_BITS) - 1, yfull))
    # 11, 12: scale products, (w-1) x 18 unsigned; the length's 18 x 18 unsigned
    a10 = [delay(a, 9, f"a{ax}") for ax, a in zip(axes, a1, strict=True)]
    p12 = [pipe.mul(a, y_in, name=f"{prefix}_p{ax}12")
           for ax, a in zip(axes, a10, strict=True)]
    # 13, 14: u = floor(2 a Y / 2**(18+k-OF)) = (a Y) >> (17+k-OF); |u| <= 2**(OF+1) + 1;
    # the shift amount is added up a clock ahead. The shift by its multiples of 8 at
    # 13, by the rest at 14 before the rounding: the whole shift in the clock after
    # the multiplier's output register was the lighting stage's limit (seed 1 at
    # d7b3536, 7.86 ns from the MULT18X18D, 6.35 of it routing).
    ks12 = reg(delay(k6, 5, "k") + (RSQRT_BITS - 1 - OF), "ks12")
    ub = OF + 3
    def shifted(value, amount, bits):  # value >> (amount's ``bits``), a mux per bit
        for b in reversed(bits):
            value = Mux(amount[b], value >> (1 << b), value)
        return value

    uc13 = [reg(shifted(pv, ks12, range(3, len(ks12)))[:ub + 7], f"uc{ax}13",
                unsigned(ub + 7)) for ax, pv in zip(axes, p12, strict=True)]
    kf13 = reg(ks12[:3], "kf13")
    # 14: +-(u + 1) >> 1: round half up of the magnitude, then the sign (symmetric);
    # ~u + 1 = -u gives (-u) >> 1 = -((u + 1) >> 1) from the same adder
    neg13 = [delay(n, 12, f"neg{ax}") for ax, n in zip(axes, neg1, strict=True)]
    u14 = []
    for ax, uc, neg in zip(axes, uc13, neg13, strict=True):
        u = Signal(unsigned(ub), name=f"{prefix}_u{ax}13")
        m.d.comb += u.eq(shifted(uc, kf13, range(3)))
        us = Cat(u, Const(0, 1)).as_signed()
        sv = Mux(neg, ~us, us)
        u14.append(reg((sv + 1) >> 1, f"u{ax}14", signed(p.output_format.width)))
    res = {"u": u14, "zero": delay(zero6, 8, "zero"), "clamped": delay(clamped1, 13, "clamped")}
    if p.with_length:
        # 11, 12: m1 * y; 13: floor(2 lm) = (m1c Y) >> (17 - hi); 14: round, clamp at
        # 2**18-1 (a test of the bits above 18)
        plen12 = pipe.mul(delay(m1c7, 3, "m1c"), y_in, name=f"{prefix}_plen12")
        hi12 = delay(hi6, 6, "hi")
        l13 = reg(Mux(hi12, plen12 >> (RSQRT_BITS - 2), plen12 >> (RSQRT_BITS - 1)), "l13",
                  unsigned(LEN_FRAC + 3))
        lr = Signal(unsigned(LEN_FRAC + 3), name=f"{prefix}_lr13")
        m.d.comb += lr.eq((l13 + 1) >> 1)
        lmax = (1 << (LEN_FRAC + 1)) - 1
        res["len_mant"] = reg(Mux(lr[LEN_FRAC + 1:].any(), lmax, lr), "lm14",
                              unsigned(LEN_FRAC + 1))
        res["len_exp"] = delay(k6, 8, "k13")
        res["sq_mant"] = delay(m1c7, 7, "sqm")
        res["sq_exp"] = delay(bs6, 8, "sqe")
    return res
