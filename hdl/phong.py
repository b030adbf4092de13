"""DirectPhong approximator: y = x**n as 2**-(n * -log2(x)), two segment tables."""

from amaranth.hdl import Cat, Module, Mux, Signal, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from hdl.pipeline import StallPipeline, dsp_mul
from hdl.reciprocal import leading_zeros
from model.phong import PhongParams

__all__ = ["PHONG_LATENCY", "DirectPhong", "phong_stages"]

#: Clocks from ``(x, n)`` to ``(y, clamped)`` in :func:`phong_stages`.
PHONG_LATENCY = 13


class DirectPhong(wiring.Component):
    """The specular exponentiation of the Phong model, ``y ~= x**n``.

    The formats, the algorithm, the error budget, the widths and the measured error are
    documented in ``model/phong.py``, which also computes both tables this unit holds
    in ROM.

    Parameters
    ----------
    x_frac, n_frac, y_frac : int
        X, N, Y: fraction bits of x (UQ1.X), n (UQ8.N) and y (UQ1.Y); defaults 15, 4, 15
        (``PHONG_X``, ``PHONG_N``, ``PHONG_Y``).
    l_frac : int
        Fraction bits of L = -log2(x) (default 22: L in UQ4.22).
    log_index_bits, exp_index_bits : int
        log2 of the segment counts of the g = 1 - log2(m) table and of the 2**-f table
        (defaults 8, 8).
    log_guard_bits, exp_guard_bits : int
        Table fraction bits beyond L's and beyond y's (defaults 3, 5).
    See :class:`model.phong.PhongParams` for the ranges each is validated against.

    Members
    -------
    i : ``In(stream.Signature(StructLayout({"x": unsigned(X+1), "n": unsigned(N+8)})))``
        ``x`` in UQ1.X, ``n`` in UQ8.N, any codes.
    o : ``Out(stream.Signature(StructLayout({"y": unsigned(Y+1), "clamped": unsigned(1)})))``
        ``y`` in UQ1.Y, in [0, 1.0]; at the defaults within 1.65 ulp of 2**-15
        (5.0e-5) of x**n over every x code for every n code in range; non-decreasing
        in x, non-increasing in n. Out-of-range input (x above 1.0, n above 128) is
        saturation: the result is that of x = 1.0 or n = 128, and ``clamped`` is 1.
        Exact special cases: n = 0 gives 1.0 (0**0 = 1 included), x = 0 with n > 0
        gives 0, x = 1.0 gives 1.0.

    Latency 13 clocks; throughput one result per clock when ``o`` is not stalled. No
    stage holds more than one multiply or one wide add or barrel shift:

    1. saturate x and n (compares), special-case flags, leading zeros of x;
    2. normalise x (barrel shift left);
    3. read the log ROM (its read port's register);
    4. multiply c1 x dx;
    5. g = c0 * 2**DL - c1 * dx, rounded to LF bits (one subtract, a constant shift);
    6. L = lz + g (the integer part of L is a narrow add of g's carry);
    7. n x L_hi and n x L_lo (two multipliers side by side);
    8. P = (n L_hi << lo) + n L_lo (one wide add);
    9. read the 2**-f ROM, int(P) > Y (compare beside it);
    10. multiply d1 x dx;
    11. T = d0 * 2**DE - d1 * dx (one wide subtract);
    12. T >> int(P) (barrel shift right), keeping one bit below y's ulp; special cases;
    13. round half up (one increment).

    Resources at the defaults: four unsigned multipliers, 18x6 (log slope), 12x13 and
    12x13 (n x the two limbs of L), 12x18 (2**-f slope); two ROMs, 256 x 44 bits (c0 26,
    c1 18) and 256 x 33 bits (d0 21, d1 12), 19,712 bits; a 15-bit leading-zero counter,
    a 15-bit left shifter, a 17-bit right shifter; a 32-bit subtractor (g), a 38-bit
    adder (P), a 39-bit subtractor (T).
    """

    latency = PHONG_LATENCY

    def __init__(self, *, x_frac=15, n_frac=4, y_frac=15, l_frac=22, log_index_bits=8,
                 exp_index_bits=8, log_guard_bits=3, exp_guard_bits=5):
        self.params = PhongParams(
            x_frac=x_frac, n_frac=n_frac, y_frac=y_frac, l_frac=l_frac,
            log_index_bits=log_index_bits, exp_index_bits=exp_index_bits,
            log_guard_bits=log_guard_bits, exp_guard_bits=exp_guard_bits)
        p = self.params
        self.input_layout = data.StructLayout({
            "x": unsigned(p.x_format.width),
            "n": unsigned(p.n_width),
        })
        self.output_layout = data.StructLayout({
            "y": unsigned(p.y_format.width),
            "clamped": unsigned(1),
        })
        super().__init__({
            "i": In(stream.Signature(self.input_layout)),
            "o": Out(stream.Signature(self.output_layout)),
        })

    def elaborate(self, platform):
        m = Module()
        pipe = StallPipeline(m, self.i, self.o, self.latency)
        y, clamped = phong_stages(m, pipe, self.i.payload.x, self.i.payload.n, self.params)
        m.d.comb += [self.o.payload.y.eq(y), self.o.payload.clamped.eq(clamped)]
        return m


def phong_stages(m, pipe: StallPipeline, x, n, p: PhongParams, *, prefix="phong"):
    """The approximator's datapath inside another unit's pipeline.

    Takes ``x`` (X + 1 bits) and ``n`` (N + 8 bits) at stage 0 and returns the registered
    ``(y, clamped)`` of stage ``PHONG_LATENCY``; the caller delays its side data by the
    same count with ``pipe.delay``. The tables are added as
    ``m.submodules[prefix + "_log_table"]`` and ``m.submodules[prefix + "_exp_table"]``.
    """
    X, Y, LF = p.x_frac, p.y_frac, p.l_frac
    DL, DE = p.log_dx_bits, p.exp_dx_bits
    GE = p.exp_table_frac
    if len(x) != p.x_format.width or len(n) != p.n_width:
        raise ValueError(f"x, n are {len(x)}, {len(n)} bits; the approximator was built "
                         f"for {p.x_format.width}, {p.n_width}")

    def reg(value, name, shape=None):
        return pipe.reg(value, name=f"{prefix}_{name}", shape=shape)

    def delay(value, cycles, name):
        return pipe.delay(value, cycles, name=f"{prefix}_{name}")

    # 1: saturation and the special cases. x >= 1.0 is its top bit (the code has X+1
    # bits); below that the X low bits are the whole value, normalised from stage 2 on.
    x_ge_one = x[X]
    n_over = n > p.n_max
    xl1 = reg(x[:X], "xl1")
    lz1 = reg(leading_zeros(m, x[:X], name=f"{prefix}_lz0"), "lz1")  # X for x = 0
    n1 = reg(Mux(n_over, p.n_max, n), "n1", unsigned(p.n_width))
    one1 = reg((n == 0) | x_ge_one, "one1")
    zero1 = reg((x == 0) & (n != 0), "zero1")
    clamped1 = reg((x > p.x_one) | n_over, "clamped1")
    # 2: x << lz has its leading one at bit X-1; the X-1 bits below are the mantissa's
    # fraction f (x = 0 gives f = 0, its result is the special case)
    f2 = reg((xl1 << lz1)[:p.mant_frac], "f2")
    # 3: log ROM row = top KL bits of f; the read port's register is this stage
    c0, c1, d0, d1 = p.tables
    log_rom = Memory(
        shape=data.StructLayout({"c0": unsigned(p.c0_bits), "c1": unsigned(p.c1_bits)}),
        depth=len(c0),
        init=[{"c0": int(a), "c1": int(b)} for a, b in zip(c0, c1, strict=True)])
    m.submodules[f"{prefix}_log_table"] = log_rom
    lrd = log_rom.read_port(domain="sync")
    m.d.comb += [lrd.addr.eq(f2[DL:]), lrd.en.eq(pipe.en)]
    dx3 = reg(f2[:DL], "dx3")
    # 4: c1 * dx, (GL-KL+1) x DL bits unsigned
    prod4 = reg(dsp_mul(lrd.data.c1, dx3), "prod4")
    c0_4 = reg(lrd.data.c0, "c0_4")
    # 5: g at GL+DL fraction bits is c0 * 2**DL - c1 * dx >= 0 (the table checks the
    # last row's last position), GL+DL+1 bits; c0 carries half an L ulp, so dropping
    # the DL + GL - LF low bits rounds to nearest. g <= 1.0 + 1/2 ulp: LF+1 bits.
    diff5 = Signal(unsigned(p.c0_bits + DL), name=f"{prefix}_diff5")
    m.d.comb += diff5.eq((c0_4 << DL) - prod4)
    g5 = reg(diff5[p.g_shift:p.g_shift + LF + 1], "g5")
    # 6: L = lz + g in UQ(LI).LF; g's bit LF (g = 1.0, at x a power of two) carries into
    # the integer part, a narrow add: lz + 1 <= X fits LI = bit_length(X) bits
    lz5 = delay(lz1, 4, "lz")
    L6 = reg(Cat(g5[:LF], lz5 + g5[LF]), "L6", unsigned(p.l_width))
    # 7: n * L exactly, as two limbs of L side by side (each operand <= 18 bits):
    # (8+N) x hi and (8+N) x lo bits unsigned
    lo = p.limb_lo_bits
    n6 = delay(n1, 5, "n")
    ph7 = reg(dsp_mul(n6, L6[lo:]), "ph7")
    pl7 = reg(dsp_mul(n6, L6[:lo]), "pl7")
    # 8: P = n L in UQ12.(N+LF), exact: n L < 2**(8+N) 2**LW, so (8+N)+LW bits
    P8 = reg((ph7 << lo) + pl7, "P8", unsigned(p.p_width))
    # 9: 2**-f ROM row = top KE bits of frac(P); int(P) > Y makes the result 0
    d_rom = Memory(
        shape=data.StructLayout({"d0": unsigned(p.d0_bits), "d1": unsigned(p.d1_bits)}),
        depth=len(d0),
        init=[{"d0": int(a), "d1": int(b)} for a, b in zip(d0, d1, strict=True)])
    m.submodules[f"{prefix}_exp_table"] = d_rom
    erd = d_rom.read_port(domain="sync")
    frac8, pint8 = P8[:p.p_frac], P8[p.p_frac:]
    m.d.comb += [erd.addr.eq(frac8[DE:]), erd.en.eq(pipe.en)]
    dx9 = reg(frac8[:DE], "dx9")
    big9 = reg(pint8 > Y, "big9")
    sh9 = reg(pint8[:p.shift_bits], "sh9")  # int(P) when not big: in [0, Y]
    # 10: d1 * dx, (GE-KE) x DE bits unsigned
    prod10 = reg(dsp_mul(erd.data.d1, dx9), "prod10")
    d0_10 = reg(erd.data.d0, "d0_10")
    # 11: T = 2**-f at GE+DE fraction bits, exact, in (0.5, 1.0]: GE+DE+1 bits
    t11 = reg((d0_10 << DE) - prod10, "t11", unsigned(p.t_width))
    # 12: y before rounding, at Y+1 fraction bits: T >> (GE+DE-Y-1) is wiring (Y+2 bits,
    # at most 2**(Y+1)), then >> int(P). The special cases enter here as the codes
    # that round to 1.0 and to 0.
    sh11 = delay(sh9, 2, "sh")
    shifted = t11[GE + DE - Y - 1:] >> sh11
    special_zero = delay(zero1, 10, "zero") | delay(big9, 2, "big")
    th12 = reg(Mux(delay(one1, 10, "one"), 1 << (Y + 1), Mux(special_zero, 0, shifted)),
               "th12", unsigned(Y + 2))
    # 13: round half up (values are positive: ties away from zero), <= 2**Y
    y13 = reg((th12 + 1) >> 1, "y13", unsigned(Y + 1))
    return y13, delay(clamped1, 12, "clamped")
