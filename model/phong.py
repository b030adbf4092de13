"""DirectPhong approximator y = x**n: golden model, ROM contents and float64 reference.

Contract (shared with ``hdl/phong.py``)
---------------------------------------
Inputs: ``x`` in UQ1.X (X = ``x_frac``, default 15: ``PHONG_X``, X + 1 bits), the base
cos(angle) in [0, 1]; ``n`` in UQ8.N (N = ``n_frac``, default 4: ``PHONG_N``, N + 8 bits),
the specular exponent in [0, 128] (OpenGL's shininess range), step 2**-N.
Outputs: ``y`` in UQ1.Y (Y = ``y_frac``, default 15: ``PHONG_Y``), and the flag
``clamped``:

    y ~= x**n,   x in [0, 1], n in [0, 128],   y in [0, 1].

Out-of-range codes saturate: x codes above 1.0 (2**X) are taken as 1.0, n codes above
128.0 (128 * 2**N) as 128.0, and ``clamped`` = 1 (either input was out of range). The
result is then that of the saturated inputs.

Special cases, exact: n = 0 gives y = 1.0 for every x, x = 0 included (0**0 = 1, the
limit of x**0 as x -> 0+, which is also what OpenGL's specular term does for a zero
exponent); x = 0 with n > 0 gives 0; x = 1 gives 1.0.

Algorithm: y = 2**-(n L), L = -log2(x) >= 0
--------------------------------------------
1. Normalise: for 0 < x < 1, ``lz`` = leading zeros of the X-bit code (the code is below
   2**X), and ``x << lz`` has its leading one at bit X-1; the X-1 bits below it are the
   fraction f of the mantissa m in [1, 2): x = m * 2**-(lz+1), so

       L = lz + g(m),   g(m) = 1 - log2(m) in (0, 1].

2. g(m) from a table of 2**KL (KL = ``log_index_bits``, default 8) segments of [1, 2):
   the top KL bits of f pick segment i, the DL = X-1-KL low bits ``dx`` are the position
   in it. The nodes are c0[i] = g(1 + i/2**KL) - o[i], o[i] being a minimax offset
   (below): with the segment slope stored as the difference of consecutive nodes,
   c1[i] = c0[i] - c0[i+1], the piecewise-linear g is continuous, so L is monotonic in
   x by construction. g ~= c0[i] - c1[i] * dx / 2**DL, exact at GL + DL fraction bits
   (GL = LF + ``log_guard_bits``), rounded once to LF = ``l_frac`` bits (default 22):
   L in UQ4.22 at the defaults (the integer part lz + carry is at most X = 15; 22
   rather than 20 fraction bits because L's rounding is amplified up to 88.7 times, see
   the budget: at 20 bits it alone would cost 1.4 ulp; 22 is the most for which the
   2**-f multiplier below takes all of frac(P) within 18 bits).
   The ROM's c0 carries the rounding constant 2**(GL-LF-1), so the rounding costs no
   adder: the stage is one subtraction and a constant shift (the values are positive,
   so the floor of value + 1/2 is round to nearest, ties away from zero).
   Minimax offset: g is convex, the chord of segment i lies above it by at most E[i]
   (at the logarithmic mean of the segment ends); the best line is the chord lowered by
   E[i]/2. A node between two segments takes the mean of their offsets,
   o[i] = (E[i-1] + E[i]) / 4; the end nodes E[0]/2 and E[2**KL - 1]/2.
3. P = n * L exactly, in UQ12.(N+LF) (UQ12.26 at the defaults). L is 26 bits, over the
   18-bit operand limit: it is split in two limbs (13 + 13 bits), each multiplied by n
   (12 bits), and recombined with one add: P = (n * L_hi << 13) + n * L_lo.
4. y = 2**-P = 2**-frac(P) >> int(P). If int(P) > Y the result is below half an output
   ulp (2**-P <= 2**-(Y+1)) and y = 0. Otherwise 2**-f, f = frac(P) in [0, 1), from a
   table of 2**KE (KE = ``exp_index_bits``, default 8) segments: the top KE bits of f
   are the segment, the DE = N + LF - KE low bits (18 at the defaults: no bit of P is
   dropped) the position. The nodes are the function's own values rounded to
   GE = Y + ``exp_guard_bits`` bits, d0[0] = 1.0 and d0[2**KE] = 0.5 exactly, and
   d1[i] = d0[i] - d0[i+1]; T = d0[i] * 2**DE - d1[i] * dx is exact at GE + DE bits,
   continuous and monotonic, and T(0) = 1.0. y = T >> int(P), rounded to Y bits (to
   nearest, ties away from zero), the only rounding after step 2.

Monotonicity: L is non-increasing in x (continuous piecewise-linear g with decreasing
nodes, a monotonic rounding, and continuity across binades: g(2-) ~= 0 and g(1) ~= 1),
and T is decreasing in f with T(1-) >= 0.5 = T(0)/2 across integers of P. So y is
non-decreasing in x for fixed n and non-increasing in n for fixed x, by construction;
:func:`accuracy` measures both over the whole grid (no violation).

Error budget (defaults; output ulp 2**-15 = 3.05e-5)
---------------------------------------------------
An error dL in L moves y by y ln2 n dL. With y = 2**-(nL), the factor y n ln2 is at
most 128 ln2 = 88.7 (n = 128, x near 1, y near 1) and at most 1/(e L) in general, so
only x within a few thousandths of 1 (L < 0.004) amplifies L's error by the full 88.7,
and there m is in the last segment of the log table. Per step:

1. normalisation: exact.
2. g interpolation: the minimax error is E/2, E = h**2/8 max|g''| = 2**-16 / (8 m**2
   ln2): 1.4e-6 at m = 1 (where L >= 1 and the amplification is at most 0.37), 3.5e-7
   in the last segment: times 88.7, 3.1e-5 = 1.0 ulp, the dominant term (2**9 segments
   quarter it: see below). Node rounding: 2**-(GL+1) = 1.5e-8 (0.04 ulp). Rounding g
   to LF = 22 bits: 2**-23 = 1.2e-7 (0.35 ulp). Measured over every x code in (0, 1):
   |L + log2(x)| <= 1.48e-6, <= 4.4e-7 in the last segment, and the amplified sum
   max(min(88.7, 1/(e L)) |dL|) = 1.30 ulp.
3. P = n L: exact.
4. 2**-f chord error <= h**2/8 (ln2)**2 = 9.2e-7 (0.03 ulp); node rounding
   2**-(GE+1) = 4.8e-7 (0.016 ulp); both scaled down by 2**-int(P). The y = 0 rule for
   int(P) > Y errs by at most half an ulp; the final rounding by half an ulp.

Sum: 1.30 (the measured amplified L error) + 0.05 + 0.5 = 1.85 ulp. Measured by
:func:`accuracy` over every x code in [0, 1] for every n code in [0, 128] (67,143,681
points): maximum
1.643 ulp = 5.0e-5 = 2**-14.3 (at x = 1 - 2**-15, n = 123.875), mean 0.071 ulp, 99.5%
of the results correctly rounded; no monotonicity violation. The target was 2**-10
(32 ulp). Schlick's x / (n - n x + x) measured the same way errs by up to 0.20 at
n = 128 (0.65 at n = 1/16), Lyon's g = 8 form by up to 0.033 at n = 128 (0.94 at x = 0,
n = 1/16, where it does not reach 0). With 2**9 log segments (log_index_bits = 9,
log_guard_bits = 4, 31,488 ROM bits) the maximum is 0.966 ulp, faithful; with 2**10,
0.82 ulp (55,552 ROM bits), the g and final roundings then dominating.

For n = 1 and X = Y the result is x itself, exactly, at every code (the error before
the final rounding stays below half an ulp).

Widths (defaults in brackets)
-----------------------------
* lz: range(X + 1); f: X - 1 bits [14]; dx: DL = X - 1 - KL bits [6].
* log ROM: c0 GL + 1 bits (c0 <= 1.0 + rounding constant) [26], c1 GL - KL + 1 bits,
  at least 2 (c1 <= log2(1 + 2**-KL) 2**GL < 2**(GL-KL+1)) [18]; multiplier c1 x dx
  [18x6].
* g: GL + DL + 1 bits before the shift, LF + 1 bits after (g <= 1.0) [23].
* L: LI + LF bits, LI = bit_length(X) [4 + 22 = 26], limbs lo = ceil(LW/2), hi = LW - lo
  [13, 13]; multipliers n x L_hi, n x L_lo [12x13, 12x13].
* P: (8 + N) + LW bits [38], N + LF fraction bits [26].
* exp ROM: d0 GE + 1 bits (d0 <= 1.0) [21], d1 GE - KE bits, at least 2
  (d1 < 2**-KE ln2 2**GE) [12]; multiplier d1 x dx [12x18].
* T: GE + DE + 1 bits [39]; y: Y + 1 bits [16].
* ROM: 2**KL (c0 + c1) + 2**KE (d0 + d1) bits [256 x 44 + 256 x 33 = 19,712].
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np

from model.formats import (
    DSP_OPERAND_BITS,
    PHONG_N,
    PHONG_X,
    PHONG_Y,
    Fixed,
    bit_length,
    check_width,
    round_shift,
)

__all__ = [
    "COMPARE_N",
    "PhongParams",
    "accuracy",
    "edge_inputs",
    "exhaustive_inputs",
    "exp_table",
    "l_code",
    "log_table",
    "lyon",
    "phong_model",
    "phong_reference",
    "random_inputs",
    "schlick",
    "sweep",
]

#: Integer part of the n format (UQ8.N): n < 256, in range up to 128.
N_INT_BITS = PHONG_N.int_bits
#: Largest exponent, OpenGL's GL_SHININESS limit.
N_MAX = 128
#: Exponents whose error :func:`accuracy` reports one by one.
COMPARE_N = (2, 10, 50, 128)
#: Lyon's approximation order.
LYON_G = 8


@dataclass(frozen=True)
class PhongParams:
    """Widths of the DirectPhong approximator (all validated on construction).

    x_frac : X, fraction bits of x (UQ1.X, X + 1 bits), in [4, 16].
    n_frac : N, fraction bits of n (UQ8.N, N + 8 bits), in [0, 8].
    y_frac : Y, fraction bits of y (UQ1.Y, Y + 1 bits), in [4, 16].
    l_frac : LF, fraction bits of L = -log2(x), in [8, 28]; L has at most 5 + 28 bits,
        so its two limbs, at most 17 bits each, always fit a DSP operand.
    log_index_bits : KL, log2 of the number of segments of the g = 1 - log2(m) table,
        in [2, X - 2] (at least one bit of position dx).
    exp_index_bits : KE, log2 of the number of segments of the 2**-f table, in
        [2, min(12, N + LF - 1)].
    log_guard_bits : GL - LF, fraction bits of the log table beyond L's, in [1, 8].
    exp_guard_bits : GE - Y, fraction bits of the 2**-f table beyond y's, in [1, 8].

    Every multiplier operand is checked against the 18-bit DSP limit.
    """

    x_frac: int = PHONG_X.frac
    n_frac: int = PHONG_N.frac
    y_frac: int = PHONG_Y.frac
    l_frac: int = 22
    log_index_bits: int = 8
    exp_index_bits: int = 8
    log_guard_bits: int = 3
    exp_guard_bits: int = 5

    def __post_init__(self):
        check_width("x_frac", self.x_frac, lo=4, hi=16)
        check_width("n_frac", self.n_frac, lo=0, hi=8)
        check_width("y_frac", self.y_frac, lo=4, hi=16)
        check_width("l_frac", self.l_frac, lo=8, hi=28)
        check_width("log_index_bits", self.log_index_bits, lo=2, hi=self.x_frac - 2)
        check_width("exp_index_bits", self.exp_index_bits, lo=2,
                    hi=min(12, self.p_frac - 1))
        check_width("log_guard_bits", self.log_guard_bits, lo=1, hi=8)
        check_width("exp_guard_bits", self.exp_guard_bits, lo=1, hi=8)
        if self.c1_bits > DSP_OPERAND_BITS:
            raise ValueError(
                f"log2 multiplier would be {self.c1_bits}x{self.log_dx_bits} bits, over the "
                f"{DSP_OPERAND_BITS}-bit DSP limit: raise log_index_bits or lower "
                "l_frac or log_guard_bits")
        if self.d1_bits > DSP_OPERAND_BITS or self.exp_dx_bits > DSP_OPERAND_BITS:
            raise ValueError(
                f"2^-f multiplier would be {self.d1_bits}x{self.exp_dx_bits} bits, over the "
                f"{DSP_OPERAND_BITS}-bit DSP limit: raise exp_index_bits or lower "
                "n_frac + l_frac")
        _ = self.tables  # log_table raises if it is too coarse for x (see there)

    # ---- formats
    @property
    def x_format(self) -> Fixed:
        return Fixed(self.x_frac + 1, self.x_frac, False)

    @property
    def n_width(self) -> int:
        return N_INT_BITS + self.n_frac

    @property
    def n_format(self) -> Fixed:
        return Fixed(self.n_width, self.n_frac, False)

    @property
    def y_format(self) -> Fixed:
        return Fixed(self.y_frac + 1, self.y_frac, False)

    @property
    def x_one(self) -> int:
        """The code of x = 1.0."""
        return 1 << self.x_frac

    @property
    def n_max(self) -> int:
        """The code of n = 128.0."""
        return N_MAX << self.n_frac

    @property
    def y_one(self) -> int:
        return 1 << self.y_frac

    # ---- step 1-2: L
    @property
    def mant_frac(self) -> int:
        """Fraction bits of the normalised mantissa, X - 1."""
        return self.x_frac - 1

    @property
    def log_dx_bits(self) -> int:  # DL
        return self.mant_frac - self.log_index_bits

    @property
    def log_table_frac(self) -> int:  # GL
        return self.l_frac + self.log_guard_bits

    @property
    def c0_bits(self) -> int:
        return self.log_table_frac + 1

    @property
    def c1_bits(self) -> int:
        # c1 <= log2(1 + 2**-KL) 2**GL + 1/2 < 2**(GL-KL+1) when GL > KL; <= 2 otherwise
        return max(self.log_table_frac - self.log_index_bits + 1, 2)

    @property
    def g_shift(self) -> int:
        """Bits dropped when g is rounded to LF bits: DL + GL - LF."""
        return self.log_dx_bits + self.log_guard_bits

    @property
    def l_int_bits(self) -> int:
        return self.x_frac.bit_length()  # L <= X

    @property
    def l_width(self) -> int:
        return self.l_int_bits + self.l_frac

    @property
    def l_format(self) -> Fixed:
        return Fixed(self.l_width, self.l_frac, False)

    @property
    def limb_lo_bits(self) -> int:
        return (self.l_width + 1) // 2

    @property
    def limb_hi_bits(self) -> int:
        return self.l_width - self.limb_lo_bits

    # ---- step 3-4: P and 2^-P
    @property
    def p_frac(self) -> int:
        return self.n_frac + self.l_frac

    @property
    def p_width(self) -> int:
        return self.n_width + self.l_width

    @property
    def exp_dx_bits(self) -> int:  # DE
        return self.p_frac - self.exp_index_bits

    @property
    def exp_table_frac(self) -> int:  # GE
        return self.y_frac + self.exp_guard_bits

    @property
    def d0_bits(self) -> int:
        return self.exp_table_frac + 1

    @property
    def d1_bits(self) -> int:
        # d1 <= (1 - 2**-2**-KE) 2**GE + 1/2 < ln2 2**(GE-KE) + 1/2 < 2**(GE-KE) when
        # GE - KE >= 2; <= 2 otherwise
        return max(self.exp_table_frac - self.exp_index_bits, 2)

    @property
    def t_width(self) -> int:
        return self.exp_table_frac + self.exp_dx_bits + 1

    @property
    def shift_bits(self) -> int:
        """Bits of the final right shift int(P) in [0, Y]."""
        return self.y_frac.bit_length()

    # ---- resources
    @property
    def rom_bits(self) -> int:
        return ((1 << self.log_index_bits) * (self.c0_bits + self.c1_bits)
                + (1 << self.exp_index_bits) * (self.d0_bits + self.d1_bits))

    @property
    def multipliers(self) -> list[str]:
        return [f"{self.c1_bits}x{self.log_dx_bits} unsigned (log2 slope x position)",
                f"{self.n_width}x{self.limb_hi_bits} unsigned (n x L high limb)",
                f"{self.n_width}x{self.limb_lo_bits} unsigned (n x L low limb)",
                f"{self.d1_bits}x{self.exp_dx_bits} unsigned (2^-f slope x position)"]

    @cached_property
    def tables(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(c0, c1, d0, d1): the two ROMs, from :func:`log_table` and :func:`exp_table`."""
        return (*log_table(self), *exp_table(self))


def log_table(p: PhongParams) -> tuple[np.ndarray, np.ndarray]:
    """(c0, c1) of the g(m) = 1 - log2(m) ROM, 2**KL rows of integer codes at GL bits.

    c0 holds the minimax-offset node plus the rounding constant 2**(GL-LF-1);
    c1 = node[i] - node[i+1] >= 0 (the slope times the segment width).
    """
    k = 1 << p.log_index_bits
    a = 1.0 + np.arange(k, dtype=np.float64) / k
    b = a + 1.0 / k

    def g(m):
        return 1.0 - np.log2(m)

    star = (b - a) / np.log(b / a)  # where g' equals the chord's slope
    chord_err = g(a) + (g(b) - g(a)) * (star - a) * k - g(star)  # > 0, g is convex
    offset = np.empty(k + 1)
    offset[0], offset[k] = chord_err[0] / 2, chord_err[-1] / 2
    offset[1:k] = (chord_err[:-1] + chord_err[1:]) / 4
    ends = np.append(a, 2.0)
    scale = float(1 << p.log_table_frac)
    node = np.floor((g(ends) - offset) * scale + 0.5).astype(np.int64)
    c1 = node[:-1] - node[1:]
    c0 = node[:-1] + (1 << (p.log_guard_bits - 1))
    assert c1.min() >= 0 and c1.max() < (1 << p.c1_bits)
    assert c0.min() > 0 and c0.max() < (1 << p.c0_bits)
    # g at the last x code below 1.0 (last position of the last segment) is about
    # 2**-X / ln2 and the minimax offset about E/2: too few segments make it negative.
    if (c0[-1] << p.log_dx_bits) - c1[-1] * ((1 << p.log_dx_bits) - 1) < 0:
        raise ValueError(
            f"log2 table of 2^{p.log_index_bits} segments is too coarse for x_frac = "
            f"{p.x_frac}: g = 1 - log2(m) would go negative just below x = 1.0; raise "
            "log_index_bits")
    return c0, c1


def exp_table(p: PhongParams) -> tuple[np.ndarray, np.ndarray]:
    """(d0, d1) of the 2**-f ROM, 2**KE rows of integer codes at GE bits.

    d0[i] = 2**-(i / 2**KE) rounded (d0[0] = 1.0 exactly), d1[i] = d0[i] - d0[i+1] with
    the end node 0.5 exactly: T is continuous, decreasing, and T(1-) >= T(0) / 2.
    """
    k = 1 << p.exp_index_bits
    scale = float(1 << p.exp_table_frac)
    node = np.floor(2.0 ** (-np.arange(k + 1, dtype=np.float64) / k) * scale + 0.5)
    node = node.astype(np.int64)
    assert node[0] == 1 << p.exp_table_frac and node[k] == 1 << (p.exp_table_frac - 1)
    d1 = node[:-1] - node[1:]
    assert d1.min() >= 0 and d1.max() < (1 << p.d1_bits)
    return node[:-1], d1


def _leading_zeros(v: np.ndarray, width: int) -> np.ndarray:
    """Leading zeros of ``width``-bit codes (``width`` for 0): frexp's exponent is the
    bit length, exact for integers below 2**53."""
    return width - bit_length(v)


def l_code(p: PhongParams, x: np.ndarray) -> np.ndarray:
    """Steps 1-2: the UQ(LI).LF code of L ~= -log2(x) for x codes (integer arrays).

    Meaningful for 0 < x < 1.0; for x = 0 and x >= 1.0 (the special cases, whose results
    do not depend on L) it is whatever the datapath computes from the X low bits.
    """
    X, LF = p.x_frac, p.l_frac
    # 1: normalise the X low bits
    xl = np.asarray(x, dtype=np.int64) & (p.x_one - 1)
    lz = _leading_zeros(xl, X)
    f = (xl << lz) & ((1 << p.mant_frac) - 1)
    # 2: g(m) by interpolation, rounded to LF bits by the floor shift (c0 carries 1/2)
    c0, c1 = p.tables[:2]
    DL = p.log_dx_bits
    idx = f >> DL
    dx = f & ((1 << DL) - 1)
    g = ((c0[idx] << DL) - c1[idx] * dx) >> p.g_shift
    return (lz << LF) + g


def phong_model(p: PhongParams, inputs: dict) -> dict:
    """Bit-exact outputs {"y", "clamped"} for inputs {"x", "n"} (integer arrays)."""
    x = p.x_format.check_codes(np.asarray(inputs["x"], dtype=np.int64), "x")
    n = p.n_format.check_codes(np.asarray(inputs["n"], dtype=np.int64), "n")
    # x and n broadcast against each other; steps 1-2 run on x's own shape.
    clamped = (x > p.x_one) | (n > p.n_max)
    return {"y": phong_unchecked(p, x, n), "clamped": clamped.astype(np.int64)}


def phong_unchecked(p: PhongParams, x: np.ndarray, n) -> np.ndarray:
    """The y output of phong_model for int64 codes already known to be in range."""
    ns = np.minimum(n, p.n_max)
    one = (ns == 0) | (x >= p.x_one)
    zero = (x == 0) & ~one
    L = l_code(p, x)
    # 3: P = n * L, exact
    P = ns * L
    ip = P >> p.p_frac
    fp = P & ((1 << p.p_frac) - 1)
    # 4: 2^-frac(P), exact at GE + DE bits, then >> int(P) and one rounding to Y bits
    d0, d1 = p.tables[2:]
    DE = p.exp_dx_bits
    ie = fp >> DE
    de = fp & ((1 << DE) - 1)
    t = (d0[ie] << DE) - d1[ie] * de
    big = ip > p.y_frac
    sh = np.where(big, 0, ip)
    y = round_shift(t, p.exp_table_frac + DE - p.y_frac + sh)
    return np.where(one, p.y_one, np.where(zero | big, 0, y))


@lru_cache(maxsize=64)
def phong_table(p: PhongParams, n: int) -> np.ndarray:
    """y of every x code in [0, 1.0] for the exponent code n (read-only): the model
    itself, tabulated, so ``phong_table(p, n)[x]`` is ``phong_unchecked(p, x, n)`` bit
    for bit for those x. For callers with many fragments and few exponents."""
    t = phong_unchecked(p, np.arange(p.x_one + 1, dtype=np.int64), np.int64(n))
    t.setflags(write=False)
    return t


def phong_reference(p: PhongParams, inputs: dict) -> np.ndarray:
    """x**n in float64 for the saturated inputs (0**0 = 1)."""
    x, n = _values(p, inputs)
    return np.power(x, n)


def _values(p: PhongParams, inputs: dict) -> tuple[np.ndarray, np.ndarray]:
    x = np.minimum(np.asarray(inputs["x"], dtype=np.int64), p.x_one) * p.x_format.ulp
    n = np.minimum(np.asarray(inputs["n"], dtype=np.int64), p.n_max) * p.n_format.ulp
    return x, n


def schlick(x: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Schlick's x / (n - n x + x) (1994), float64; 1.0 at n = 0 (0/0 at x = 0)."""
    x, n = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(n, np.float64))
    den = n - n * x + x
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n == 0, 1.0, x / np.where(den == 0, 1.0, den))


def lyon(x: np.ndarray, n: np.ndarray, g: int = LYON_G) -> np.ndarray:
    """Lyon's max(0, 1 - (n/g)(1 - x))**g (1993), float64."""
    return np.maximum(0.0, 1.0 - (np.asarray(n) / g) * (1.0 - np.asarray(x))) ** g


def random_inputs(p: PhongParams, rng: np.random.Generator, n: int) -> dict:
    """Mostly in range: x uniform (half), log-uniform over binades, or just below 1.0;
    n uniform in [0, 128] or small; about one vector in 16 has an out-of-range code."""
    kind = rng.integers(0, 16, n)
    binade = rng.integers(0, p.x_frac, n)
    xlog = (1 << binade) | (rng.integers(0, 1 << 30, n) & ((1 << binade) - 1))
    xnear = p.x_one - rng.integers(0, 1 << max(p.x_frac - 6, 1), n)
    x = np.where(kind < 8, rng.integers(0, p.x_one + 1, n), np.where(kind < 12, xlog, xnear))
    x = np.where(kind == 15, rng.integers(0, 1 << p.x_format.width, n), x)
    nsmall = rng.integers(0, 16 << p.n_frac, n)
    nn = np.where(rng.integers(0, 4, n) == 0, nsmall, rng.integers(0, p.n_max + 1, n))
    nn = np.where(kind == 14, rng.integers(0, 1 << p.n_width, n), nn)
    return {"x": x.astype(np.int64), "n": nn.astype(np.int64)}


def _x_edges(p: PhongParams) -> list[int]:
    one = p.x_one
    vals = {0, 1, 2, 3, one - 1, one - 2, one, one + 1, (1 << p.x_format.width) - 1,
            one >> 1, (one >> 1) + 1, (one >> 1) - 1}
    for k in range(p.x_frac):
        vals |= {1 << k, (2 << k) - 1}
    return sorted(vals)


def _n_edges(p: PhongParams) -> list[int]:
    u = 1 << p.n_frac  # the code of 1.0
    return sorted({0, 1, 2, u - 1, u, u + 1, 2 * u, 10 * u, 50 * u, p.n_max - 1, p.n_max,
                   p.n_max + 1, (1 << p.n_width) - 1})


def edge_inputs(p: PhongParams) -> dict:
    """Every pair of the edge x codes (0, 1 ulp, powers of two and their neighbours, 1.0,
    above 1.0, the largest code) and edge n codes (0, 1 ulp, 1, 2, 10, 50, 128 - 1 ulp,
    128, above 128, the largest code)."""
    xs, ns = np.meshgrid(_x_edges(p), _n_edges(p), indexing="ij")
    return {"x": xs.ravel().astype(np.int64), "n": ns.ravel().astype(np.int64)}


def exhaustive_inputs(p: PhongParams, n_codes=None) -> dict:
    """Every x code (in range and beyond) at each n code of ``n_codes``; by default
    1 ulp, 1, 2, 10, 50, 128 - 1 ulp and 128."""
    if n_codes is None:
        u = 1 << p.n_frac
        n_codes = [1, u, 2 * u, 10 * u, 50 * u, p.n_max - 1, p.n_max]
    n_codes = p.n_format.check_codes(np.asarray(n_codes, dtype=np.int64), "n")
    x = np.arange(1 << p.x_format.width, dtype=np.int64)
    return {"x": np.tile(x, n_codes.size), "n": np.repeat(n_codes, x.size)}


def sweep(p: PhongParams, block: int = 64):
    """The whole in-range grid, every x code in [0, 1] for every n code in [0, 128].

    Yields (n_codes, y) per block of n codes: y[j, :] is the model's output for
    n = n_codes[j] and x codes 0 ... 2**X, in that order.
    """
    x = np.arange(p.x_one + 1, dtype=np.int64)
    for start in range(0, p.n_max + 1, block):
        n_codes = np.arange(start, min(start + block, p.n_max + 1), dtype=np.int64)
        y = phong_model(p, {"x": x[None, :], "n": n_codes[:, None]})["y"]
        yield n_codes, y


def accuracy(p: PhongParams | None = None) -> dict:
    """Error of the model against float64 x**n over every x code for every n code in
    range, with Schlick's and Lyon's approximations measured on the same grid."""
    p = p or PhongParams()
    ulp = p.y_format.ulp
    x = np.arange(p.x_one + 1, dtype=np.int64)
    xv = x * p.x_format.ulp
    names = ("directphong", "schlick", "lyon_g8")
    stats = {k: {"max": -1.0, "sum": 0.0, "where": (0, 0), "per_n": {}} for k in names}
    compare = {int(c): v for v, c in zip(COMPARE_N, p.n_format.from_float(COMPARE_N),
                                         strict=True)}
    half_ulp_count = 0
    mono_x = mono_n = 0  # largest violations, in output codes
    prev = None
    count = 0
    for n_codes, y in sweep(p):
        nv = n_codes[:, None] * p.n_format.ulp
        ref = np.power(xv[None, :], nv)
        errs = {"directphong": np.abs(y * ulp - ref),
                "schlick": np.abs(schlick(xv[None, :], nv) - ref),
                "lyon_g8": np.abs(lyon(xv[None, :], nv) - ref)}
        half_ulp_count += int((errs["directphong"] <= ulp / 2).sum())
        count += y.size
        for k, err in errs.items():
            s = stats[k]
            s["sum"] += float(err.sum())
            j = int(np.argmax(err))
            if err.flat[j] > s["max"]:
                s["max"] = float(err.flat[j])
                s["where"] = (int(x[j % x.size]), int(n_codes[j // x.size]))
            for code, value in compare.items():
                row = np.nonzero(n_codes == code)[0]
                if row.size:
                    s["per_n"][str(value)] = float(err[row[0]].max())
        mono_x = max(mono_x, int(-np.diff(y, axis=1).min()))
        rows = y if prev is None else np.vstack([prev, y])
        mono_n = max(mono_n, int(np.diff(rows[:, :-1], axis=0).max()))  # x < 1 columns
        prev = y[-1:]
    dp = stats["directphong"]
    return {
        "unit": "phong",
        "formats": {"x": str(p.x_format), "n": str(p.n_format), "y": str(p.y_format),
                    "clamped": "unsigned 1-bit"},
        "inputs": count,
        "domain": (f"every x code in [0, 1] ({p.x_one + 1}) for every n code in [0, 128] "
                   f"({p.n_max + 1}); codes beyond saturate and are exactly those of 1.0 "
                   "and 128"),
        "max_err_ulp": dp["max"] / ulp,
        "mean_err_ulp": dp["sum"] / count / ulp,
        "max_abs_err": dp["max"],
        "max_abs_err_log2": float(np.log2(dp["max"])),
        "mean_abs_err": dp["sum"] / count,
        "worst_input": {"x": dp["where"][0], "n": dp["where"][1]},
        "worst_input_value": {"x": dp["where"][0] * p.x_format.ulp,
                              "n": dp["where"][1] * p.n_format.ulp},
        "correctly_rounded_share": half_ulp_count / count,
        "monotonic_x_max_violation": mono_x,
        "monotonic_n_max_violation": max(mono_n, 0),
        "comparison": {k: {"max_abs_err": s["max"], "mean_abs_err": s["sum"] / count,
                           "worst_input": {"x": s["where"][0], "n": s["where"][1]},
                           "max_abs_err_per_n": s["per_n"]}
                       for k, s in stats.items()},
        "l_format": str(p.l_format),
        "segments": {"log2": 1 << p.log_index_bits, "exp2": 1 << p.exp_index_bits},
        "rom_word_bits": {"c0": p.c0_bits, "c1": p.c1_bits, "d0": p.d0_bits,
                          "d1": p.d1_bits},
        "rom_bits": p.rom_bits,
        "multipliers": p.multipliers,
    }
