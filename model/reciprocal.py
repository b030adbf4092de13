"""Reciprocal divider: golden model, ROM contents and float64 reference.

Contract (shared with ``hdl/reciprocal.py``)
--------------------------------------------
Input ``q``: an unsigned integer code Q of ``width`` bits (default 24, ``RECIP_IN``).
Output: ``mant`` in UQ1.F (F = ``out_frac``, default 17: ``RECIP_MANT``), ``shift``
unsigned, and the flag ``zero``, such that

    1/Q ~= mant * 2**-F * 2**-shift,   mant * 2**-F in [1, 2),  shift in [0, width].

A q = 1/w carried with P fraction bits (Q = q * 2**P) gives 1/q = 2**P / Q, so the
caller adds P to the exponent. The input's exponent range is ``width`` binades, so q
can span a near/far ratio of up to 2**(width-1) (2**23 at the default).

Q = 0 saturates: ``mant`` all ones (just below 2.0), ``shift`` 0, ``zero`` = 1; the
value is larger than any non-zero result (1/1 = 1.0).

Algorithm
---------
1. Normalise: ``lz`` = leading zeros of Q, ``Qn = Q << lz``, so m = Qn / 2**(width-1)
   is in [1, 2) with M = width-1 fraction bits f.
2. Segment: the top K = ``index_bits`` bits of f pick a segment of [1, 2) (2**K of them);
   the D = M-K low bits ``dx`` are the position t = dx / 2**D inside it.
3. y = 2/m in (1, 2] ~= c0[i] - c1[i] * t, with c0, c1 in UQ.G, G = F + ``guard_bits``:
   c1 is the drop of 2/m across the segment, c0 the value at its start lowered by half
   the chord's largest error (minimax for a convex function). Product ``c1 * dx`` is
   rounded to G bits, then y is rounded to F bits (ties away from zero).
4. 1/Q = y * 2**(lz - width); a y that rounds up to 2.0 becomes 1.0 one binade up.

Error: the segment error is at most 2**-(2K+1) (2**-19 at K = 9, a quarter of an output
ulp), so with the final rounding every result is faithful (error below 1 ulp); see
``accuracy`` and ``tests/test_reciprocal.py`` for the exhaustive measurement.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from model.formats import (
    DSP_OPERAND_BITS,
    RECIP_IN,
    RECIP_MANT,
    Fixed,
    check_width,
    leading_zeros,
)

__all__ = [
    "ReciprocalParams",
    "accuracy",
    "edge_inputs",
    "random_inputs",
    "reciprocal_model",
    "reciprocal_reference",
    "reciprocal_table",
]


@dataclass(frozen=True)
class ReciprocalParams:
    """Widths of the reciprocal divider (all validated on construction).

    width : input bits of Q, in [2, 32].
    out_frac : fraction bits F of the output mantissa (UQ1.F), in [4, 17], so that the
        mantissa (F+1 bits) can feed one 18-bit DSP operand downstream.
    index_bits : K, log2 of the number of table segments, in [1, width-1].
    guard_bits : fraction bits of the table beyond F, in [2, 8].
    """

    width: int = RECIP_IN.width
    out_frac: int = RECIP_MANT.frac
    index_bits: int = 9
    guard_bits: int = 5

    def __post_init__(self):
        check_width("width", self.width, lo=2, hi=32)
        check_width("out_frac", self.out_frac, lo=4, hi=DSP_OPERAND_BITS - 1)
        check_width("index_bits", self.index_bits, lo=1, hi=self.width - 1)
        check_width("guard_bits", self.guard_bits, lo=2, hi=8)
        if self.c1_bits > DSP_OPERAND_BITS or self.dx_bits > DSP_OPERAND_BITS:
            raise ValueError(
                f"reciprocal multiplier would be {self.c1_bits}x{self.dx_bits} bits, over the "
                f"{DSP_OPERAND_BITS}-bit DSP limit: raise index_bits or lower out_frac")
        self.table  # noqa: B018 (computed once here, so that a table that does not fit is an error)

    @property
    def mant_frac(self) -> int:  # M
        return self.width - 1

    @property
    def dx_bits(self) -> int:  # D
        return self.mant_frac - self.index_bits

    @property
    def table_frac(self) -> int:  # G
        return self.out_frac + self.guard_bits

    @property
    def c0_bits(self) -> int:
        return self.table_frac + 2  # c0 < 2

    @property
    def c1_bits(self) -> int:
        # c1 <= 2 - 2/(1 + 2**-K) < 2**(1-K)
        return max(self.table_frac + 1 - self.index_bits, 1)

    @property
    def shift_bits(self) -> int:
        return self.width.bit_length()

    @property
    def input_format(self) -> Fixed:
        return Fixed(self.width, 0, False)

    @property
    def mant_format(self) -> Fixed:
        return Fixed(self.out_frac + 1, self.out_frac, False)

    @property
    def rom_bits(self) -> int:
        return (1 << self.index_bits) * (self.c0_bits + self.c1_bits)

    @cached_property
    def table(self) -> tuple[np.ndarray, np.ndarray]:
        return reciprocal_table(self)


def reciprocal_table(p: ReciprocalParams) -> tuple[np.ndarray, np.ndarray]:
    """(c0, c1) integer codes in UQ.G for each of the 2**K segments; the ROM's contents."""
    n = 1 << p.index_bits
    a = 1.0 + np.arange(n, dtype=np.float64) / n
    b = a + 1.0 / n
    fa, fb = 2.0 / a, 2.0 / b
    x_star = np.sqrt(a * b)  # where the tangent of 2/x is parallel to the chord
    chord_at_star = fa + (fb - fa) * (x_star - a) * n
    chord_err = chord_at_star - 2.0 / x_star
    scale = float(1 << p.table_frac)
    c0 = np.floor((fa - chord_err / 2) * scale + 0.5).astype(np.int64)
    c1 = np.floor((fa - fb) * scale + 0.5).astype(np.int64)
    if c0.max() >= 1 << p.c0_bits or c1.max() >= 1 << p.c1_bits:
        raise ValueError(
            f"reciprocal table does not fit its ROM fields with index_bits={p.index_bits} and "
            f"out_frac + guard_bits={p.table_frac}: lower index_bits or raise guard_bits")
    return c0, c1


def _leading_zeros(q: np.ndarray, width: int) -> np.ndarray:
    # the highest set bit of the low `width` bits wins (width <= 32 here)
    return leading_zeros(q, width)


def reciprocal_model(p: ReciprocalParams, inputs: dict) -> dict:
    """Bit-exact outputs {"mant", "shift", "zero"} for inputs {"q"} (integer arrays)."""
    q = p.input_format.check_codes(np.asarray(inputs["q"], dtype=np.int64), "q")
    return reciprocal_unchecked(p, q)


def reciprocal_unchecked(p: ReciprocalParams, q: np.ndarray) -> dict:
    """reciprocal_model of an int64 array q already known to be in range."""
    zero = q == 0
    lz = _leading_zeros(q, p.width)
    qn = q << lz  # Q = 0: 0 << width is 0 (width <= 32)
    f = qn & ((1 << p.mant_frac) - 1)
    idx = f >> p.dx_bits
    dx = f & ((1 << p.dx_bits) - 1)
    c0, c1 = p.table
    prod = c1.take(idx) * dx
    if p.dx_bits:
        prod = (prod + (1 << (p.dx_bits - 1))) >> p.dx_bits
    y = c0.take(idx) - prod
    drop = p.table_frac - p.out_frac
    r = (y + (1 << (drop - 1))) >> drop
    carry = r >> (p.out_frac + 1)  # rounded up to 2.0
    mant = np.where(carry == 1, 1 << p.out_frac, r)
    shift = p.width - lz - carry
    mant = np.where(zero, (1 << (p.out_frac + 1)) - 1, mant)
    shift = np.where(zero, 0, shift)
    return {"mant": mant, "shift": shift, "zero": zero.astype(np.int64)}


def reciprocal_value(p: ReciprocalParams, out: dict) -> np.ndarray:
    """The real number a model or hardware output stands for."""
    return out["mant"] * 2.0 ** -p.out_frac * 2.0 ** -np.asarray(out["shift"], dtype=np.float64)


def reciprocal_reference(p: ReciprocalParams, inputs: dict) -> np.ndarray:
    """Exact 1/Q in float64 (inf for Q = 0)."""
    q = np.asarray(inputs["q"], dtype=np.float64)
    with np.errstate(divide="ignore"):
        return 1.0 / q


def random_inputs(p: ReciprocalParams, rng: np.random.Generator, n: int) -> dict:
    """Log-uniform codes across every binade (and so every leading-zero count)."""
    binade = rng.integers(0, p.width, n)
    low = rng.integers(0, 1 << 62, n, dtype=np.int64) & ((1 << binade) - 1)
    return {"q": (1 << binade) | low}


def edge_inputs(p: ReciprocalParams) -> dict:
    w = p.width
    vals = {0, 1, 2, 3, (1 << w) - 1, (1 << w) - 2, 1 << (w - 1), (1 << (w - 1)) + 1,
            (1 << (w - 1)) - 1}
    for k in range(w):
        vals |= {1 << k, (2 << k) - 1}
    return {"q": np.array(sorted(vals), dtype=np.int64)}


def exhaustive_mantissas(p: ReciprocalParams) -> dict:
    """Every normalised input, Q in [2**(w-1), 2**w): every mantissa the table sees."""
    return {"q": np.arange(1 << (p.width - 1), 1 << p.width, dtype=np.int64)}


#: The whole input space that matters, for exhaustive RTL runs (``make long``).
exhaustive_inputs = exhaustive_mantissas


def accuracy(p: ReciprocalParams | None = None) -> dict:
    """Exhaustive error of the model against exact 1/Q over every mantissa."""
    p = p or ReciprocalParams()
    inputs = exhaustive_mantissas(p)
    q = inputs["q"]
    out = reciprocal_model(p, inputs)
    # Exact comparison in integers: the result's ulp is 2**-(F + shift); the exact value
    # in those units is 2**(F + shift) / Q. Scale everything by Q to stay in integers.
    e = p.out_frac + out["shift"]
    ulp_err_num = np.abs(out["mant"] * q - (np.int64(1) << e))  # / Q, in ulps
    ulp_err = ulp_err_num / q.astype(np.float64)
    rel_err = np.abs(reciprocal_value(p, out) * q - 1.0)
    # correctly rounded: within half an ulp of the exact value (no exact ties occur)
    correct = 2 * ulp_err_num <= q
    worst = int(np.argmax(ulp_err))
    return {
        "unit": "reciprocal",
        "formats": {"q": str(p.input_format), "mant": str(p.mant_format),
                    "shift": f"unsigned {p.shift_bits}-bit"},
        "inputs": int(q.size),
        "domain": f"every mantissa: Q in [2^{p.width - 1}, 2^{p.width})",
        "max_err_ulp": float(ulp_err.max()),
        "mean_err_ulp": float(ulp_err.mean()),
        # absolute error of the mantissa (in [1, 2)) against 2**shift / Q
        "max_abs_err": float(ulp_err.max() * 2.0 ** -p.out_frac),
        "mean_abs_err": float(ulp_err.mean() * 2.0 ** -p.out_frac),
        "max_rel_err": float(rel_err.max()),
        "max_rel_err_log2": float(np.log2(rel_err.max())),
        "mean_rel_err": float(rel_err.mean()),
        "worst_input": {"q": int(q[worst])},
        "faithful": bool(ulp_err.max() < 1.0),
        "correctly_rounded_share": float(correct.mean()),
        "rom_bits": p.rom_bits,
        "multipliers": [f"{p.c1_bits}x{p.dx_bits} unsigned"],
    }
