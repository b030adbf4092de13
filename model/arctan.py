"""Arctan ROM (equi-angular cube-map address correction): golden model, ROM, reference.

Contract (shared with ``hdl/arctan.py``)
----------------------------------------
Input ``a``: a cube-face coordinate in S1.F (F = ``frac``, default 14: ``FACE_COORD``,
F + 2 bits signed, so that both -1.0 and +1.0 are exact codes).
Output ``y`` in the same format, and the flag ``clamped``:

    y ~= (4/pi) atan(a),   a in [-1, 1]   (maps [-1, 1] onto [-1, 1]; +-1.0 exact).

Codes with |a| > 1.0 (2**F < |code|, which S1.F can hold) are saturation: |a| is clamped
to 1.0, so ``y`` = +-1.0 exactly (+-2**F, the sign of ``a``) and ``clamped`` = 1.

Algorithm
---------
1. Sign-magnitude: u = min(|a|, 1.0), an F+1-bit unsigned code in [0, 2**F]. The
   result is y = sign(a) * f(u), with f rounded on the magnitude (to nearest, ties away
   from zero), so y(-a) == -y(a) bit-exactly for every code.
2. Segment: the top K = ``segment_bits`` fraction bits of u pick one of 2**K segments
   of [0, 1]: idx = u >> T with T = F - K, and t = u mod 2**T is the position in it.
   u = 1.0 gives idx = 2**K, t = 0, which is why the ROM has 2**K + 1 rows.
3. Row i of the ROM holds c0[i] = (4/pi) atan(i / 2**K) rounded to G = F + ``guard_bits``
   fraction bits, and d[i] = c0[i+1] - c0[i] (d[2**K] = 0): one read gives both.
   f = c0[idx] * 2**T + d[idx] * t is exact at G + T fraction bits (one multiply
   d x t); it is rounded once, by G + T - F bits, to F bits.

The samples are the function's own values at the segment ends, not a minimax-adjusted
offset: the interpolation then passes exactly through the rounded samples, which makes
three properties hold by construction at every parameter set: y(0) = 0, y(+-1) = +-1.0
exactly, and y is monotonic (non-decreasing) with |y| <= 1.0, so no output saturation
is needed. The price is that the chord of the concave (4/pi) atan lies below it, by at
most h**2/8 * max|f''| = 0.1 ulp at K = 7 (h = 2**-K, max|f''| = (4/pi) 3 sqrt(3)/8);
a minimax offset (half that error, both signs) measured 0.59 instead of 0.61 ulp at
the defaults, not worth losing those properties.

Error at the defaults (F = 14, K = 7, G = 18), measured exhaustively over all 2**16
codes by :func:`accuracy`: at most 0.615 ulp of 2**-14, mean 0.255 ulp: faithful.

Widths
------
* u: F + 1 bits unsigned (|a| is F + 2 bits: the most negative code has |a| = 2**(F+1)).
* c0: G + 1 bits unsigned (row 2**K holds 1.0 = 2**G).
* d: G - K + 1 bits unsigned (at most ceil((4/pi) 2**(G-K)) < 2**(G-K+1) when G > K;
  2 bits when G = K, since the rounded steps can then reach 2). The multiplier is d x t,
  (G - K + 1) x T unsigned: 12 x 7 at the defaults; none when T = 0 (K = F).
* sum: c0 * 2**T + d * t <= 2**(G+T), G + T + 1 bits; rounded result <= 2**F, F + 1 bits.
* ROM: (2**K + 1) rows x (c0 + d) bits = 129 x 31 = 3,999 bits at the defaults.

Texel solid angle
-----------------
:func:`accuracy` also measures what the correction is for: the spread (largest over
smallest) of the solid angle of the texels of a cube face, 256 texels a side, addressed
by the plain ratio a, and by this ROM's output y (the texel edges in a are where the
ROM's output code crosses a texel boundary; found from the model's results over every
code, see :func:`texel_solid_angle_spread`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np

from model.formats import DSP_OPERAND_BITS, FACE_COORD, Fixed, check_width, round_shift

__all__ = [
    "ArctanParams",
    "accuracy",
    "arctan_model",
    "arctan_reference",
    "arctan_table",
    "edge_inputs",
    "exhaustive_inputs",
    "random_inputs",
    "texel_solid_angle_spread",
]

#: Texels along one side of a cube face, for the solid-angle figures.
FACE_TEXELS = 256


@dataclass(frozen=True)
class ArctanParams:
    """Widths of the arctan ROM (all validated on construction).

    frac : fraction bits F of input and output (S1.F, F + 2 bits), in [6, 16], so that
        the F + 2-bit result can feed one 18-bit DSP operand downstream.
    segment_bits : K, log2 of the number of interpolation segments over [0, 1], in
        [2, F].
    guard_bits : fraction bits of the table beyond F, in [0, 8].
    """

    frac: int = FACE_COORD.frac
    segment_bits: int = 7
    guard_bits: int = 4

    def __post_init__(self):
        check_width("frac", self.frac, lo=6, hi=DSP_OPERAND_BITS - 2)
        check_width("segment_bits", self.segment_bits, lo=2, hi=self.frac)
        check_width("guard_bits", self.guard_bits, lo=0, hi=8)
        if self.d_bits > DSP_OPERAND_BITS or self.t_bits > DSP_OPERAND_BITS:
            raise ValueError(
                f"arctan multiplier would be {self.d_bits}x{self.t_bits} bits, over the "
                f"{DSP_OPERAND_BITS}-bit DSP limit: raise segment_bits or lower guard_bits")

    @property
    def width(self) -> int:
        return self.frac + 2

    @property
    def t_bits(self) -> int:  # T
        return self.frac - self.segment_bits

    @property
    def table_frac(self) -> int:  # G
        return self.frac + self.guard_bits

    @property
    def c0_bits(self) -> int:
        return self.table_frac + 1  # c0 <= 1.0 = 2**G

    @property
    def d_bits(self) -> int:
        return max(self.table_frac - self.segment_bits + 1, 2)

    @property
    def round_bits(self) -> int:
        """Bits dropped by the final rounding, G + T - F."""
        return self.guard_bits + self.t_bits

    @property
    def rows(self) -> int:
        return (1 << self.segment_bits) + 1

    @property
    def one(self) -> int:
        """The code of 1.0."""
        return 1 << self.frac

    @property
    def input_format(self) -> Fixed:
        return Fixed(self.width, self.frac, True)

    @property
    def output_format(self) -> Fixed:
        return Fixed(self.width, self.frac, True)

    @property
    def rom_bits(self) -> int:
        return self.rows * (self.c0_bits + self.d_bits)

    @property
    def multipliers(self) -> list[str]:
        return [f"{self.d_bits}x{self.t_bits} unsigned"] if self.t_bits else []

    @cached_property
    def table(self) -> tuple[np.ndarray, np.ndarray]:
        return arctan_table(self)


def arctan_table(p: ArctanParams) -> tuple[np.ndarray, np.ndarray]:
    """(c0, d) integer codes at G fraction bits for each of the 2**K + 1 rows; the ROM."""
    n = 1 << p.segment_bits
    x = np.arange(n + 1, dtype=np.float64) / n
    c0 = np.floor(4.0 / np.pi * np.arctan(x) * (1 << p.table_frac) + 0.5).astype(np.int64)
    c0[-1] = 1 << p.table_frac  # exactly 1.0 (float64 atan(1) * 4/pi is 1.0 anyway)
    d = np.append(np.diff(c0), 0)
    assert c0[0] == 0 and d.min() >= 0
    assert c0.max() < (1 << p.c0_bits) and d.max() < (1 << p.d_bits)
    return c0, d


def arctan_model(p: ArctanParams, inputs: dict) -> dict:
    """Bit-exact outputs {"y", "clamped"} for inputs {"a"} (integer arrays)."""
    a = p.input_format.check_codes(np.asarray(inputs["a"], dtype=np.int64), "a")
    clamped = np.abs(a) > p.one
    return {"y": arctan_unchecked(p, a), "clamped": clamped.astype(np.int64)}


def arctan_unchecked(p: ArctanParams, a: np.ndarray) -> np.ndarray:
    """The y output of arctan_model for an int64 array a already known to be in range."""
    u = np.abs(a)
    np.minimum(u, p.one, out=u)
    idx = u >> p.t_bits
    t = u & ((1 << p.t_bits) - 1)
    c0, d = p.table
    s = c0[idx] << p.t_bits
    s += d[idx] * t
    r = round_shift(s, p.round_bits)  # s >= 0: half up, i.e. ties away from zero
    return np.where(a < 0, -r, r)


@lru_cache(maxsize=16)
def arctan_lookup(p: ArctanParams) -> np.ndarray:
    """y of every input code (read-only), indexed by a - min_code: the model itself,
    tabulated, so ``arctan_lookup(p)[a - min_code]`` is ``arctan_unchecked(p, a)``."""
    fmt = p.input_format
    t = arctan_unchecked(p, np.arange(fmt.min_code, fmt.max_code + 1, dtype=np.int64))
    t.setflags(write=False)
    return t


def arctan_reference(p: ArctanParams, inputs: dict) -> np.ndarray:
    """(4/pi) atan(a) in float64, with a clamped to [-1, 1] as the unit documents."""
    a = p.input_format.to_float(inputs["a"])
    return 4.0 / np.pi * np.arctan(np.clip(a, -1.0, 1.0))


def random_inputs(p: ArctanParams, rng: np.random.Generator, n: int) -> dict:
    """Codes uniform over [-1, 1], and one in eight over the whole S1.F range."""
    fmt = p.input_format
    inside = rng.integers(-p.one, p.one + 1, n)
    anywhere = rng.integers(fmt.min_code, fmt.max_code + 1, n)
    return {"a": np.where(rng.random(n) < 0.125, anywhere, inside).astype(np.int64)}


def _rounding_ties(p: ArctanParams, count: int = 8) -> list[int]:
    """Magnitudes whose interpolated value lies exactly half-way between two outputs."""
    if p.round_bits == 0:
        return []
    u = np.arange(p.one + 1, dtype=np.int64)
    c0, d = p.table
    s = (c0[u >> p.t_bits] << p.t_bits) + d[u >> p.t_bits] * (u & ((1 << p.t_bits) - 1))
    ties = u[(s & ((1 << p.round_bits) - 1)) == 1 << (p.round_bits - 1)]
    return [int(v) for v in ties[:: max(len(ties) // count, 1)][:count]]


def edge_inputs(p: ArctanParams) -> dict:
    """Zero, +-1 ulp, +-1.0, +-(1.0 - 1 ulp), the extremes of S1.F, codes just beyond
    +-1.0, every segment boundary and its neighbours, and rounding ties; both signs."""
    fmt, one = p.input_format, p.one
    mags = {0, 1, 2, one - 2, one - 1, one, one + 1, one + 2, 2 * one - 1, 2 * one}
    for i in range(1, 1 << p.segment_bits):
        b = i << p.t_bits
        mags |= {b - 1, b, b + 1}
    mags |= set(_rounding_ties(p))
    codes = {c for m in mags for c in (m, -m)}
    codes = sorted(c for c in codes if fmt.min_code <= c <= fmt.max_code)
    return {"a": np.array(codes, dtype=np.int64)}


def exhaustive_inputs(p: ArctanParams) -> dict:
    """Every code of S1.F, in order."""
    fmt = p.input_format
    return {"a": np.arange(fmt.min_code, fmt.max_code + 1, dtype=np.int64)}


def _face_solid_angles(sx: np.ndarray, sy: np.ndarray) -> np.ndarray:
    """Solid angle of each rectangle [sx[i], sx[i+1]] x [sy[j], sy[j+1]] of the face z = 1.

    The solid angle of [0, x] x [0, y] on the plane z = 1 is atan(x y / sqrt(1 + x^2 +
    y^2)); a rectangle's is the inclusion-exclusion of its four corners.
    """
    x, y = np.meshgrid(sx, sy, indexing="ij")
    corner = np.arctan2(x * y, np.sqrt(1.0 + x * x + y * y))
    return corner[1:, 1:] - corner[:-1, 1:] - corner[1:, :-1] + corner[:-1, :-1]


def texel_solid_angle_spread(p: ArctanParams | None = None, texels: int = FACE_TEXELS,
                             *, corrected: bool = True, ideal: bool = False) -> float:
    """Largest over smallest texel solid angle of one cube face, ``texels`` a side.

    Plain (``corrected=False``): texel k covers the face coordinate a in
    [-1 + 2k/n, -1 + 2(k+1)/n]. Corrected: texel k is addressed where the corrected
    coordinate y is in that interval. With ``ideal`` y is the exact (4/pi) atan(a), and
    the edges are a = tan(pi/4 y) at the texel boundaries. Otherwise y is this ROM's
    output: every input code goes to the texel floor((y + 1)/2 n) of its output (1.0
    to the last), so a texel is a run of consecutive codes (y is monotonic) and its edges
    lie half-way between its first code and the one before, and its last code and the
    one after, clipped to [-1, 1] at the face's own edges.
    """
    p = p or ArctanParams()
    bounds = np.linspace(-1.0, 1.0, texels + 1)
    if not corrected:
        edges = bounds
    elif ideal:
        edges = np.tan(np.pi / 4 * bounds)
        edges[0], edges[-1] = -1.0, 1.0
    else:
        a = np.arange(-p.one, p.one + 1, dtype=np.int64)
        y = arctan_model(p, {"a": a})["y"]
        # texel = floor((y + 1)/2 * n), in exact integers: (y + one) * n // (2 one)
        texel = np.minimum((y + p.one) * texels // (2 * p.one), texels - 1)
        assert np.all(np.diff(texel) >= 0), "the corrected address must be monotonic"
        first = np.searchsorted(texel, np.arange(texels), side="left")
        if np.any(np.diff(first) <= 0):
            raise ValueError(f"{texels} texels a side: some texel gets no input code at F = "
                             f"{p.frac}; the address is too coarse")
        inner = (a[first[1:]] - 0.5) * p.input_format.ulp  # between two codes
        edges = np.concatenate([[-1.0], inner, [1.0]])
    omega = _face_solid_angles(edges, edges)
    return float(omega.max() / omega.min())


def accuracy(p: ArctanParams | None = None) -> dict:
    """Exhaustive error of the model against float64 (4/pi) atan(a) over every code."""
    p = p or ArctanParams()
    inputs = exhaustive_inputs(p)
    a = inputs["a"]
    out = arctan_model(p, inputs)
    ulp = p.output_format.ulp
    err = np.abs(p.output_format.to_float(out["y"]) - arctan_reference(p, inputs))
    err_ulp = err / ulp
    inside = np.abs(a) <= p.one
    worst = int(np.argmax(err_ulp))
    y_in = out["y"][inside]
    return {
        "unit": "arctan",
        "formats": {"a": str(p.input_format), "y": str(p.output_format),
                    "clamped": "unsigned 1-bit"},
        "inputs": int(a.size),
        "domain": (f"every S1.{p.frac} code, a in [{p.input_format.min_code * ulp:g}, "
                   f"{p.input_format.max_code * ulp:g}]; the mean_* figures are over the "
                   f"{int(inside.sum())} codes in [-1, 1] (the {int((~inside).sum())} beyond "
                   "saturate to exactly +-1.0 and are counted in clamped_*)"),
        "max_err_ulp": float(err_ulp.max()),
        "mean_err_ulp": float(err_ulp[inside].mean()),
        "max_abs_err": float(err.max()),
        "mean_abs_err": float(err[inside].mean()),
        "worst_input": {"a": int(a[worst])},
        "worst_input_value": float(a[worst] * ulp),
        "faithful": bool(err_ulp.max() < 1.0),
        "correctly_rounded_share": float((err_ulp[inside] <= 0.5).mean()),
        "clamped_inputs": int(out["clamped"].sum()),
        "clamped_max_err_ulp": float(err_ulp[~inside].max()),
        "odd_symmetric": bool(np.array_equal(
            arctan_model(p, {"a": -a[1:]})["y"], -out["y"][1:])),
        "monotonic": bool(np.all(np.diff(y_in) >= 0)),
        "segments": 1 << p.segment_bits,
        "rom_rows": p.rows,
        "rom_word_bits": {"c0": p.c0_bits, "d": p.d_bits},
        "rom_bits": p.rom_bits,
        "multipliers": p.multipliers,
        "face_texels": FACE_TEXELS,
        "texel_solid_angle_spread_plain": texel_solid_angle_spread(p, corrected=False),
        "texel_solid_angle_spread_arctan": texel_solid_angle_spread(p),
        "texel_solid_angle_spread_arctan_exact": texel_solid_angle_spread(p, ideal=True),
    }
