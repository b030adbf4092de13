"""DirectPhong approximator: y = x**n as 2**-(n * -log2(x)), two segment tables."""

from amaranth.hdl import Cat, Const, Module, Mux, Signal, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from hdl.pipeline import StallPipeline
from hdl.reciprocal import COARSE_GROUP_BITS, coarse_shift, leading_zeros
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
    stage holds more than one multiply or one wide add or barrel shift (for a 200 MHz
    ECP5 target; ``pipe.mul`` products and ``pipe.rom`` tables are, on ECP5, DSPs and
    block RAMs with their own registers, ``hdl/ecp5.py``):

    1. saturate x and n (compares), special-case flags, leading zeros of x, and x
       shifted by their multiple of 8;
    2. normalise x (the shift by lz % 8), the log ROM's address register;
    3. the log ROM's data register;
    4. c1 and dx in the multiplier's operand registers;
    5. the product c1 x dx; lz and lz + 1;
    6. g = c0 * 2**DL - c1 * dx, rounded to LF bits (one subtract, a constant shift),
       L = lz + g (g's carry picks lz + 1): into the operand registers of 7's products;
    7. n x L_hi and n x L_lo (two multipliers side by side);
    8. P = (n L_hi << lo) + n L_lo (one wide add), the 2**-f ROM's address register;
    9. the 2**-f ROM's data register, int(P) > Y (compare beside it);
    10. d1 and dx in the multiplier's operand registers; d0 * 2**DE plus the rounding
        half 2**(c + int(P)), c = GE + DE - Y - 1;
    11. the product d1 x dx;
    12. T + half = d0 * 2**DE + half - d1 * dx (one wide subtract);
    13. y = (T + half) >> (c + int(P) + 1) (barrel shift right: the rounding half up of
        T >> (c + int(P)) in one), special cases.

    Resources at the defaults: four unsigned multipliers, 18x6 (log slope), 12x13 and
    12x13 (n x the two limbs of L), 12x18 (2**-f slope); two ROMs, 256 x 44 bits (c0 26,
    c1 18) and 256 x 33 bits (d0 21, d1 12), 19,712 bits; a 15-bit leading-zero counter,
    a 15-bit left shifter (by 8 and by 0..7), an 18-bit right shifter; a 32-bit
    subtractor (g), a 38-bit adder (P), a 40-bit adder (d0 plus the half) and a 40-bit
    subtractor (T + half).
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
        pipe = StallPipeline(m, self.i, self.o, self.latency, platform=platform)
        y, clamped = phong_stages(m, pipe, self.i.payload.x, self.i.payload.n, self.params)
        m.d.comb += [self.o.payload.y.eq(y), self.o.payload.clamped.eq(clamped)]
        return m


def phong_stages(m, pipe: StallPipeline, x, n, p: PhongParams, *, prefix="phong"):
    """The approximator's datapath inside another unit's pipeline.

    Takes ``x`` (X + 1 bits) and ``n`` (N + 8 bits) at stage 0 and returns the registered
    ``(y, clamped)`` of stage ``PHONG_LATENCY``; the caller delays its side data by the
    same count with ``pipe.delay``. The tables are ``pipe.rom(..., name=prefix +
    "_log_table")`` and ``pipe.rom(..., name=prefix + "_exp_table")``, the products
    ``pipe.mul``: ECP5 primitives when ``pipe`` was built with an ECP5 platform
    (``hdl/ecp5.py``), otherwise their behavioural twins.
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
    # Beside the leading-zero count, x shifted by its multiple of 8 (from which 8-bit
    # groups are zero), so that stage 2 only shifts by lz % 8
    x_ge_one = x[X]
    n_over = n > p.n_max
    xl = x[:X]
    lz1 = reg(leading_zeros(m, xl, name=f"{prefix}_lz0"), "lz1")  # X for x = 0
    xc1 = reg(coarse_shift(m, xl, name=f"{prefix}_coarse0"), "xc1")
    n1 = reg(Mux(n_over, p.n_max, n), "n1", unsigned(p.n_width))
    one1 = reg((n == 0) | x_ge_one, "one1")
    zero1 = reg((x == 0) & (n != 0), "zero1")
    clamped1 = reg((x > p.x_one) | n_over, "clamped1")
    # 2: x << lz has its leading one at bit X-1; the X-1 bits below are the mantissa's
    # fraction f (x = 0 gives f = 0, its result is the special case)
    fn = Signal(p.mant_frac, name=f"{prefix}_fn")
    m.d.comb += fn.eq((xc1 << lz1[:COARSE_GROUP_BITS])[:p.mant_frac])
    f2 = reg(fn, "f2")
    # 3: log ROM row = top KL bits of f: the address register is stage 2 (as f2), the
    # data register stage 3 (pipe.rom: on ECP5 the block RAM's output register)
    c0, c1, d0, d1 = p.tables
    log3 = pipe.rom([int(a) | int(b) << p.c0_bits for a, b in zip(c0, c1, strict=True)],
                    fn[DL:], name=f"{prefix}_log_table",
                    shape=data.StructLayout({"c0": unsigned(p.c0_bits),
                                             "c1": unsigned(p.c1_bits)}))
    dx3 = reg(f2[:DL], "dx3")
    # 4, 5: c1 * dx, (GL-KL+1) x DL bits unsigned: operand registers at 4, the product
    # at 5 (pipe.mul: on ECP5 the DSP's own); beside it lz and lz + 1, for stage 6
    prod5 = pipe.mul(log3.c1, dx3, name=f"{prefix}_prod5")
    c0_5 = delay(log3.c0, 2, "c0")
    lz4 = delay(lz1, 3, "lz")
    lz5 = reg(lz4, "lz5")
    lzp5 = reg(lz4 + 1, "lzp5", unsigned(len(lz4)))
    # 6: g at GL+DL fraction bits is c0 * 2**DL - c1 * dx >= 0 (the table checks the
    # last row's last position), GL+DL+1 bits; c0 carries half an L ulp, so dropping
    # the DL + GL - LF low bits rounds to nearest. g <= 1.0 + 1/2 ulp: LF+1 bits.
    # L = lz + g in UQ(LI).LF; g's bit LF (g = 1.0, at x a power of two) carries into
    # the integer part, which picks lz + 1 over lz (lz + 1 <= X fits LI =
    # bit_length(X) bits). L is not registered in the fabric: its register is the
    # operand register of stage 7's products (on ECP5 the DSPs' own).
    diff6 = Signal(unsigned(p.c0_bits + DL), name=f"{prefix}_diff6")
    m.d.comb += diff6.eq((c0_5 << DL) - prod5)
    g6 = diff6[p.g_shift:p.g_shift + LF + 1]
    L6 = Signal(unsigned(p.l_width), name=f"{prefix}_L6")
    m.d.comb += L6.eq(Cat(g6[:LF], Mux(g6[LF], lzp5, lz5)))
    # 7: n * L exactly, as two limbs of L side by side (each operand <= 18 bits):
    # (8+N) x hi and (8+N) x lo bits unsigned; the operand registers are stage 6
    lo = p.limb_lo_bits
    n5 = delay(n1, 4, "n")
    ph7 = pipe.mul(n5, L6[lo:], name=f"{prefix}_ph7")
    pl7 = pipe.mul(n5, L6[:lo], name=f"{prefix}_pl7")
    # 8: P = n L in UQ12.(N+LF), exact: n L < 2**(8+N) 2**LW, so (8+N)+LW bits
    P = Signal(unsigned(p.p_width), name=f"{prefix}_P7")
    m.d.comb += P.eq((ph7 << lo) + pl7)
    P8 = reg(P, "P8")
    # 9: 2**-f ROM row = top KE bits of frac(P): the address register is stage 8 (as
    # P8), the data register stage 9 (pipe.rom); int(P) > Y makes the result 0
    exp9 = pipe.rom([int(a) | int(b) << p.d0_bits for a, b in zip(d0, d1, strict=True)],
                    P[DE:p.p_frac], name=f"{prefix}_exp_table",
                    shape=data.StructLayout({"d0": unsigned(p.d0_bits),
                                             "d1": unsigned(p.d1_bits)}))
    frac8, pint8 = P8[:p.p_frac], P8[p.p_frac:]
    dx9 = reg(frac8[:DE], "dx9")
    big9 = reg(pint8 > Y, "big9")
    sh9 = reg(pint8[:p.shift_bits], "sh9")  # int(P) when not big: in [0, Y]
    # 10, 11: d1 * dx, (GE-KE) x DE bits unsigned: operand registers at 10, the product
    # at 11 (pipe.mul). Beside it, d0 * 2**DE plus the rounding half of stage 13,
    # 2**(c + int(P)) with c = GE+DE-Y-1 (see 13), at 10.
    prod11 = pipe.mul(exp9.d1, dx9, name=f"{prefix}_prod11")
    c = GE + DE - Y - 1
    tw = p.t_width + 1
    d0h10 = reg((exp9.d0 << DE) + (Const(1, 1) << (sh9 + c)), "d0h10", unsigned(tw))
    d0h11 = reg(d0h10, "d0h11")
    # 12: T + half = 2**-f at GE+DE fraction bits, exact, in (0.5, 1.0] (GE+DE+1 bits),
    # plus 2**(c + int(P)): one subtract
    t12 = reg(d0h11 - prod11, "t12", unsigned(tw))
    # 13: y = round(T >> (c + int(P)), half up: values are positive, ties away from
    # zero) = (T + 2**(c + int(P))) >> (c + int(P) + 1), <= 2**Y: as the old two stages
    # (floor(T / 2**c) >> int(P), then (+ 1) >> 1) in one shift. The special cases
    # give 1.0 and 0.
    shp12 = reg(delay(sh9, 2, "sh") + 1, "shp12", unsigned(p.shift_bits + 1))
    shifted = t12[c:] >> shp12
    special_zero = delay(zero1, 11, "zero") | delay(big9, 3, "big")
    y13 = reg(Mux(delay(one1, 11, "one"), 1 << Y, Mux(special_zero, 0, shifted)),
              "y13", unsigned(Y + 1))
    return y13, delay(clamped1, 12, "clamped")
