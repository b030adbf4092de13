"""Vector normaliser v -> v/|v|: golden model, ROM contents and float64 reference.

Contract (shared with ``hdl/normalize.py``)
-------------------------------------------
Inputs ``x, y, z``: signed integer codes of ``width`` bits (w, default 16: ``VECTOR``).
The unit is scale-free: it works on the codes, so any common scale of the vector (its
number format, the 1/w of homogeneous values, the block exponent of R) cancels. The
lighting stage feeds it N' (VECTOR, w = 16), the reflected ray R (``RAY_MANT``
mantissas, w = 18) and light vectors L = Lpos - P (differences of two ``POSITION``
codes, w = 19).

Outputs:

* ``ux, uy, uz``: the unit vector v/|v| in S1.OF (OF = ``out_frac``, default 14: the
  ``VECTOR`` format), OF + 2 bits; each component within 1 ulp of the float64 value
  (measured: see :func:`accuracy`). |u_i| can exceed 1.0 by an ulp (1 + 2**-OF is
  representable, nothing saturates).
* ``zero``: set exactly for v = 0; then u = 0 (and the length is 0).
* ``clamped``: set when a component was the most negative code -2**(w-1); it is taken as
  -(2**(w-1) - 1), so that every magnitude fits w - 1 bits (one 18-bit DSP operand at
  w = 19). The results are those of the clamped vector. Differences of two (w-1)-bit
  codes, R mantissas (|r_i| <= 2**16) and unit vectors never hit it.
* with ``with_length``: ``len_mant`` in UQ1.17 (18 bits) and ``len_exp`` (unsigned), the
  length |v| ~= len_mant * 2**-17 * 2**len_exp in input-code units, len_mant in
  [2**17, 2**18) (relative error below 2**-16: m1c's truncation 2**-17 plus two
  roundings of 2**-18); both 0 for v = 0.

Algorithm
---------
1. a_i = |v_i| (after the clamp), w - 1 bits unsigned; s = ax**2 + ay**2 + az**2 exactly:
   three (w-1)x(w-1) unsigned squares, s < 3 * 2**(2w-2) < 2**(2w): S = 2w bits.
2. Normalise: lz = leading zeros of s in S bits; sn = s << lz has its leading one at bit
   S-1 and the M = S-1 bits below it are the fraction f of m1 = sn / 2**(S-1) in [1, 2).
   With b = S - lz = bit_length(s): s = ms * 4**k, k = (b-1) // 2, ms in [1, 4), and
   ms = m1 (b odd; lz odd) or ms = 2 m1 (b even; lz even: ``hi``). 1/sqrt(s) =
   rsqrt(ms) * 2**-k.
3. rsqrt(ms) in (1/2, 1] from a table of 2 x 2**K rows (K = ``index_bits``, default 8):
   one octave [1, 2) for ``hi`` = 0 and one [2, 4) for ``hi`` = 1, 2**K equal segments
   each; the row is (hi, top K bits of f), the next D = min(M - K, 18) bits ``dx`` are
   the position in the segment (the bits of f below are dropped: a relative error below
   2**-(K+D+1), 2**-26 at w = 16). The nodes are rsqrt at the segment ends lowered by a
   minimax offset (the function is convex: the chord of segment i lies above it by at
   most E[i]; a node shared by two segments takes (E[i-1] + E[i]) / 4, the end nodes
   E/2), rounded to G = 18 + ``guard_bits`` fraction bits; c1 = node[i] - node[i+1]
   (continuous, monotonic interpolation) and c0 = node[i] + 2**(G-19), the rounding
   constant, so that Y = (c0 * 2**D - c1 * dx) >> (G + D - 18) is the interpolated value
   rounded to nearest at 18 fraction bits: Y in UQ0.18, the code of y ~= rsqrt(ms) in
   (1/2, 1]; the one code 2**18 (y = 1.0, ms = 1 exactly) is clamped to 2**18 - 1.
4. U_i = +-round(a_i * Y / 2**(18 + k - OF)) (to nearest, ties away from zero, on the
   magnitude: symmetric, so u(-v) = -u(v) bit for bit). a_i * Y is one (w-1)x18 unsigned
   product; the shift 18 + k - OF is at least 18 - OF >= 2, so the rounding bit exists.
5. Length: m1c = top 18 bits of sn (UQ1.17 of m1, truncated); sqrt(s) = ms y 2**k =
   m1 y 2**(k + hi), so len_mant = round(m1c * Y / 2**(18 - hi)) (clamped to 2**18 - 1),
   len_exp = k. One more 18x18 unsigned product.

Error budget at the defaults (output ulp 2**-OF): final rounding 0.5 ulp; y's rounding
at 18 bits, relative 2**-19 / y <= 2**-18 (0.06 ulp at OF = 14, 0.25 at OF = 16);
interpolation, relative about h**2 f''/16 / f = 3/64 2**-2K (2**-20.4 at K = 8: 0.01
ulp at OF = 14); dropped bits of f: negligible. |u_i| <= 1 scales the relative terms.
Measured by :func:`accuracy` (1,048,576 random vectors, every vector in [-8, 8]^3 and
the edge vectors): at the defaults at most 0.561 ulp, mean 0.36, 95.9% within half an
ulp; at OF = 16 (the lighting stage's use, w = 16, 18, 19) at most 0.76 ulp; with 2**5
segments per octave 1.22 ulp (the table term then dominates).

Widths (defaults w = 16, OF = 14, K = 8, guard 4)
-------------------------------------------------
a_i: w - 1 [15]; squares 2w - 2 [30]; s: S = 2w [32]; lz: range(S + 1); M = S - 1 [31];
D [18]; table: c0 G + 1 bits [23], c1 G - K bits [14] (c1 < 2**(G-K-1) + 1), 512 rows
[18,944 bits]; Y 18; products a_i * Y: w - 1 + 18 [33]; k: range(w) [0, 15].
Multipliers: 3 x (w-1)x(w-1) unsigned (squares), c1 x dx (G-K)x D unsigned, 3 x (w-1)x18
unsigned (scale), and with the length one more 18x18 unsigned: 7 (8 with the length).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from model.formats import (
    DSP_OPERAND_BITS,
    VECTOR,
    Fixed,
    bit_length,
    check_width,
)

__all__ = [
    "INPUT_FIELDS",
    "LEN_FRAC",
    "RSQRT_BITS",
    "UNIT_FIELDS",
    "NormalizeParams",
    "accuracy",
    "edge_inputs",
    "length_value",
    "normalize_internals",
    "normalize_model",
    "normalize_reference",
    "outputs_from_internals",
    "random_inputs",
    "rsqrt_table",
    "small_grid",
]

INPUT_FIELDS = ("x", "y", "z")
UNIT_FIELDS = ("ux", "uy", "uz")
#: Fraction bits of the rsqrt code Y (UQ0.18, one DSP operand).
RSQRT_BITS = DSP_OPERAND_BITS
#: Fraction bits of the length mantissa (UQ1.17).
LEN_FRAC = DSP_OPERAND_BITS - 1


@dataclass(frozen=True)
class NormalizeParams:
    """Widths of the vector normaliser (all validated on construction).

    width : w, bits of each signed input component, in [4, 19]; w - 1 magnitude bits
        feed the 18-bit DSP operands.
    out_frac : OF, fraction bits of the unit vector (S1.OF, OF + 2 bits), in [4, 16], so
        that a component fits one 18-bit DSP operand downstream.
    index_bits : K, log2 of the segments per octave of the rsqrt table, in
        [2, min(10, 2w - 2)].
    guard_bits : fraction bits of the table beyond the 18 of Y, in [1, 8].
    with_length : also output |v| (``len_mant``, ``len_exp``).
    """

    width: int = VECTOR.width
    out_frac: int = VECTOR.frac
    index_bits: int = 8
    guard_bits: int = 4
    with_length: bool = False

    def __post_init__(self):
        check_width("width", self.width, lo=4, hi=DSP_OPERAND_BITS + 1)
        check_width("out_frac", self.out_frac, lo=4, hi=DSP_OPERAND_BITS - 2)
        check_width("index_bits", self.index_bits, lo=2, hi=min(10, 2 * self.width - 2))
        check_width("guard_bits", self.guard_bits, lo=1, hi=8)
        if not isinstance(self.with_length, bool):
            raise TypeError(f"with_length must be a bool, not {self.with_length!r}")
        if self.c1_bits > DSP_OPERAND_BITS:
            raise ValueError(
                f"rsqrt multiplier would be {self.c1_bits}x{self.dx_bits} bits, over the "
                f"{DSP_OPERAND_BITS}-bit DSP limit: raise index_bits or lower guard_bits")

    # ---- formats and widths
    @property
    def input_format(self) -> Fixed:
        # S1.(w-2): VECTOR at w = 16; the unit only sees codes.
        return Fixed(self.width, self.width - 2, True)

    @property
    def output_format(self) -> Fixed:
        return Fixed(self.out_frac + 2, self.out_frac, True)

    @property
    def mag_bits(self) -> int:
        return self.width - 1

    @property
    def max_mag(self) -> int:
        return (1 << self.mag_bits) - 1

    @property
    def sq_bits(self) -> int:  # one square
        return 2 * self.mag_bits

    @property
    def s_bits(self) -> int:  # S: 3 (2**(w-1) - 1)**2 < 2**(2w)
        return 2 * self.width

    @property
    def mant_frac(self) -> int:  # M
        return self.s_bits - 1

    @property
    def dx_bits(self) -> int:  # D
        return min(self.mant_frac - self.index_bits, DSP_OPERAND_BITS)

    @property
    def drop_bits(self) -> int:
        """Bits of f below dx, dropped."""
        return self.mant_frac - self.index_bits - self.dx_bits

    @property
    def table_frac(self) -> int:  # G
        return RSQRT_BITS + self.guard_bits

    @property
    def c0_bits(self) -> int:
        return self.table_frac + 1

    @property
    def c1_bits(self) -> int:
        return max(self.table_frac - self.index_bits, 2)

    @property
    def y_shift(self) -> int:
        return self.table_frac + self.dx_bits - RSQRT_BITS

    @property
    def k_bits(self) -> int:  # k in [0, w - 1]
        return (self.width - 1).bit_length()

    @property
    def len_format(self) -> Fixed:
        return Fixed(LEN_FRAC + 1, LEN_FRAC, False)

    @property
    def rows(self) -> int:
        return 2 << self.index_bits

    @property
    def rom_bits(self) -> int:
        return self.rows * (self.c0_bits + self.c1_bits)

    @property
    def multipliers(self) -> list[str]:
        b = self.mag_bits
        out = [f"3 x {b}x{b} unsigned (squares)",
               f"{self.c1_bits}x{self.dx_bits} unsigned (rsqrt slope x position)",
               f"3 x {b}x{RSQRT_BITS} unsigned (|v_i| x rsqrt)"]
        if self.with_length:
            out.append(f"{LEN_FRAC + 1}x{RSQRT_BITS} unsigned (mantissa of s x rsqrt)")
        return out

    @property
    def multiplier_count(self) -> int:
        return 7 + self.with_length

    @cached_property
    def table(self) -> tuple[np.ndarray, np.ndarray]:
        return rsqrt_table(self)


def rsqrt_table(p: NormalizeParams) -> tuple[np.ndarray, np.ndarray]:
    """(c0, c1) integer codes at G fraction bits, 2 x 2**K rows: the ROM's contents.

    Rows [0, 2**K): ms in [1, 2); rows [2**K, 2**(K+1)): ms in [2, 4). c0 holds the
    minimax node plus the rounding constant 2**(G-19); c1 = node[i] - node[i+1].
    """
    n = 1 << p.index_bits
    scale = float(1 << p.table_frac)
    c0s, c1s = [], []
    for lo in (1.0, 2.0):
        h = lo / n
        ends = lo + np.arange(n + 1, dtype=np.float64) * h
        f = ends ** -0.5
        slope = (f[1:] - f[:-1]) / h
        star = (-2.0 * slope) ** (-2.0 / 3.0)  # where f' equals the chord's slope
        chord_err = f[:-1] + slope * (star - ends[:-1]) - star ** -0.5  # > 0: convex
        offset = np.empty(n + 1)
        offset[0], offset[n] = chord_err[0] / 2, chord_err[-1] / 2
        offset[1:n] = (chord_err[:-1] + chord_err[1:]) / 4
        node = np.floor((f - offset) * scale + 0.5).astype(np.int64)
        c1s.append(node[:-1] - node[1:])
        c0s.append(node[:-1] + (1 << (p.guard_bits - 1)))
    c0, c1 = np.concatenate(c0s), np.concatenate(c1s)
    assert c1.min() >= 0 and c1.max() < (1 << p.c1_bits)
    assert c0.min() > 0 and c0.max() < (1 << p.c0_bits)
    return c0, c1


def _bit_length(a: np.ndarray) -> np.ndarray:
    # a < 2**40 is exact in float64, so frexp's exponent is the bit length (0 for 0).
    return bit_length(a, nonnegative=True)


def _vector(p: NormalizeParams, inputs: dict) -> tuple[list[np.ndarray], np.ndarray]:
    v = [p.input_format.check_codes(np.asarray(inputs[k], dtype=np.int64), k)
         for k in INPUT_FIELDS]
    clamped = (v[0] == p.input_format.min_code) | (v[1] == p.input_format.min_code) | (
        v[2] == p.input_format.min_code)
    return [np.maximum(c, -p.max_mag) for c in v], clamped


def normalize_internals(p: NormalizeParams, inputs: dict) -> dict:
    """Every intermediate of the datapath (integer arrays), for the model and the tests.

    Keys: a (3 magnitudes), neg (3 signs), clamped, s, zero, lz, hi, k, row, dx, y, m1c,
    bs (bit_length(s) - 1, so s ~= m1c * 2**(bs - 17)).
    """
    v, clamped = _vector(p, inputs)
    it = internals_unchecked(p, v, clamped)
    it["hi"] = it["hi"] == 1
    return it


def internals_unchecked(p: NormalizeParams, v: list[np.ndarray], clamped=None) -> dict:
    """normalize_internals of int64 components already clamped to >= -max_mag, with
    ``hi`` as int64 0/1 (normalize_internals makes it a bool).

    From b = bit_length(s) and bs = b - 1 (0 for s = 0): k = bs >> 1, and hi (lz = S - b
    even; S = 2w is even) is bs odd, which is 0 for s = 0 as the datapath has it."""
    a = [np.abs(c) for c in v]
    s = a[0] * a[0]
    s += a[1] * a[1]
    s += a[2] * a[2]
    zero = s == 0
    b = _bit_length(s)
    S, M, K, D = p.s_bits, p.mant_frac, p.index_bits, p.dx_bits
    assert S % 2 == 0
    lz = S - b
    sn = s << lz  # s = 0: 0 << S is 0 (S < 64)
    bs = np.where(zero, 0, b - 1)
    hi = bs & 1
    k = bs >> 1
    f = sn & ((1 << M) - 1)
    row = (f >> (M - K)) | (hi << K)  # f >> (M - K) < 2**K
    dx = (f >> p.drop_bits) & ((1 << D) - 1)
    c0, c1 = p.table
    y = c0.take(row) << D
    y -= c1.take(row) * dx
    y >>= p.y_shift
    np.minimum(y, (1 << RSQRT_BITS) - 1, out=y)
    # top 18 bits of the normalised s: UQ1.17 of m1 (truncated); 0 for s = 0
    m1c = sn >> (S - LEN_FRAC - 1) if S >= LEN_FRAC + 1 else sn << (LEN_FRAC + 1 - S)
    return {"a": a, "neg": [c < 0 for c in v], "clamped": clamped, "s": s, "zero": zero,
            "lz": lz, "hi": hi, "k": k, "row": row, "dx": dx, "y": y,
            "m1c": m1c, "bs": bs}


def normalize_model(p: NormalizeParams, inputs: dict) -> dict:
    """Bit-exact {"ux", "uy", "uz", "zero", "clamped"} (+ "len_mant", "len_exp" with
    ``with_length``) for integer input arrays {"x", "y", "z"}."""
    return outputs_from_internals(p, normalize_internals(p, inputs))


def outputs_from_internals(p: NormalizeParams, it: dict) -> dict:
    """The model's outputs from :func:`normalize_internals` (for units that embed it)."""
    out = dict(zip(UNIT_FIELDS, unit_components(p, it), strict=True))
    out["zero"] = it["zero"].astype(np.int64)
    out["clamped"] = it["clamped"].astype(np.int64)
    if p.with_length:
        out.update(length_outputs(it))
    return out


def unit_components(p: NormalizeParams, it: dict) -> list[np.ndarray]:
    """(ux, uy, uz) from :func:`normalize_internals`.

    Each is round_shift(|v_i| y, sh) with its sign: |v_i| y >= 0 (y > 0: the table
    interpolates a positive function from above its next node) and sh = RSQRT_BITS - F
    + k >= 2, so the rounding is the half-up (x + 2**(sh-1)) >> sh, one bias for the
    three. The zero vector has |v_i| = 0 and so gives 0.
    """
    sh = it["k"] + (RSQRT_BITS - p.out_frac)
    assert RSQRT_BITS - p.out_frac >= 1
    half = 1 << (sh - 1)
    out = []
    for a, neg in zip(it["a"], it["neg"], strict=True):
        mag = a * it["y"]
        mag += half
        mag >>= sh
        out.append(np.where(neg, -mag, mag))
    return out


def length_outputs(it: dict) -> dict:
    """len_mant, len_exp from :func:`normalize_internals` (with_length)."""
    # m1c y >= 0; shift 18 - hi in {17, 18}; s = 0 has m1c = 0 and so gives 0
    sh = RSQRT_BITS - it["hi"].astype(np.int64)
    lm = it["m1c"] * it["y"]
    lm += 1 << (sh - 1)
    lm >>= sh
    return {"len_mant": np.minimum(lm, (1 << (LEN_FRAC + 1)) - 1, out=lm),
            "len_exp": it["k"]}


def length_value(out: dict) -> np.ndarray:
    """|v| (input-code units) that ``len_mant``, ``len_exp`` stand for."""
    return np.ldexp(np.asarray(out["len_mant"], dtype=np.float64) * 2.0 ** -LEN_FRAC,
                    np.asarray(out["len_exp"], dtype=np.int64))


def normalize_reference(p: NormalizeParams, inputs: dict) -> tuple[np.ndarray, np.ndarray]:
    """(v/|v| as (n, 3), |v|) in float64 for the clamped codes; 0 for v = 0."""
    v, _ = _vector(p, inputs)
    vf = np.stack([c.astype(np.float64) for c in v], axis=-1)
    norm = np.sqrt(np.sum(vf * vf, axis=-1))
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.where(norm[:, None] > 0, vf / norm[:, None], 0.0)
    return u, norm


def random_inputs(p: NormalizeParams, rng: np.random.Generator, n: int) -> dict:
    """A mix: a quarter uniform codes over the full range; the rest random directions
    of log-uniform length (|v| from 1 to the largest that keeps every component in
    range), so that every exponent k, both table octaves and short vectors occur; one
    vector in 64 has one component set to the most negative code."""
    mx = p.max_mag
    uni = rng.integers(p.input_format.min_code, p.input_format.max_code + 1, (n, 3))
    d = rng.normal(size=(n, 3))
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
    length = np.exp2(rng.uniform(0.0, np.log2(mx), n))[:, None]
    dirv = np.clip(np.round(d * length), -mx, mx).astype(np.int64)
    v = np.where((rng.random(n) < 0.25)[:, None], uni, dirv)
    hit = rng.random(n) < 1 / 64
    axis = rng.integers(0, 3, n)
    v[hit, axis[hit]] = p.input_format.min_code
    return {k: v[:, j].copy() for j, k in enumerate(INPUT_FIELDS)}


def edge_inputs(p: NormalizeParams) -> dict:
    """Zero; single-axis vectors of every power of two and its neighbours, both signs
    (s a power of four: ms = 1, the clamped y); all-max and all-min; the most negative
    code in each position; (1, 1, 1) scaled; vectors whose s is just below or at a power
    of two (the octave seams); tiny vectors."""
    mn, mx = p.input_format.min_code, p.max_mag
    vecs = {(0, 0, 0), (mx, mx, mx), (-mx, -mx, -mx), (mn, mn, mn), (mx, -mx, mx),
            (1, 1, 1), (-1, 1, -1), (1, 1, 0), (1, 2, 2), (2, 3, 6), (mx, mx, 0),
            (mn, 0, 0), (0, mn, 0), (0, 0, mn), (mn, mx, 1), (mx, 1, 0), (3, 4, 0),
            (mn, mn, 0), (mx, mx - 1, mx - 2)}
    for j in range(p.mag_bits):
        for mag in {1 << j, (1 << j) - 1, (1 << j) + 1, (2 << j) - 1}:
            mag = min(mag, mx)
            if mag <= 0:
                continue
            for axis in range(3):
                for sign in (1, -1):
                    vec = [0, 0, 0]
                    vec[axis] = sign * mag
                    vecs.add(tuple(vec))
            vecs.add((mag, mag, mag))
            vecs.add((mag, -mag, 0))
    cols = np.array(sorted(vecs), dtype=np.int64)
    return {k: cols[:, j].copy() for j, k in enumerate(INPUT_FIELDS)}


def small_grid(p: NormalizeParams, r: int = 8) -> dict:
    """Every vector with components in [-r, r] (short vectors: few significant bits)."""
    r = min(r, p.max_mag)
    g = np.arange(-r, r + 1, dtype=np.int64)
    x, y, z = np.meshgrid(g, g, g, indexing="ij")
    return {"x": x.ravel(), "y": y.ravel(), "z": z.ravel()}


def _errors(p: NormalizeParams, inputs: dict) -> dict:
    out = normalize_model(p, inputs)
    u, norm = normalize_reference(p, inputs)
    got = np.stack([out[k] for k in UNIT_FIELDS], axis=-1).astype(np.float64)
    err = np.abs(got - u * (1 << p.out_frac))  # in output ulps
    res = {"out": out, "err": err.max(axis=1), "norm": norm}
    if p.with_length:
        live = norm > 0
        rel = np.zeros_like(norm)
        rel[live] = np.abs(length_value(out)[live] / norm[live] - 1.0)
        res["len_rel"] = rel
    return res


def accuracy(p: NormalizeParams | None = None, n: int = 1 << 20, seed: int = 7) -> dict:
    """Per-component error of the unit vector against float64 v/|v|, in output ulps,
    over ``n`` random vectors, every vector in [-8, 8]^3 and the edge vectors."""
    p = p or NormalizeParams()
    parts = [edge_inputs(p), small_grid(p), random_inputs(p, np.random.default_rng(seed), n)]
    inputs = {k: np.concatenate([d[k] for d in parts]) for k in INPUT_FIELDS}
    e = _errors(p, inputs)
    err = e["err"]
    worst = int(np.argmax(err))
    ulp = p.output_format.ulp
    pl = NormalizeParams(width=p.width, out_frac=p.out_frac, index_bits=p.index_bits,
                         guard_bits=p.guard_bits, with_length=True)
    lr = _errors(pl, inputs)["len_rel"]
    fmt = {k: str(p.input_format) for k in INPUT_FIELDS}
    fmt.update({k: str(p.output_format) for k in UNIT_FIELDS})
    fmt.update({"zero": "1-bit flag", "clamped": "1-bit flag", "len_mant": str(p.len_format),
                "len_exp": f"unsigned {p.k_bits}-bit"})
    return {
        "unit": "normalize",
        "formats": fmt,
        "inputs": int(err.size),
        "domain": (f"{len(parts[0]['x'])} edge vectors + every vector in [-8, 8]^3 + {n} "
                   "random (1/4 uniform codes, 3/4 random directions of log-uniform "
                   "length, 1/64 with a most negative component)"),
        "max_err_ulp": float(err.max()),
        "mean_err_ulp": float(err.mean()),
        "max_abs_err": float(err.max() * ulp),
        "mean_abs_err": float(err.mean() * ulp),
        "worst_input": {k: int(inputs[k][worst]) for k in INPUT_FIELDS},
        "within_half_ulp_share": float(np.mean(err <= 0.5)),
        "length_max_rel_err": float(lr.max()),
        "length_max_rel_err_log2": float(np.log2(lr.max())),
        "rom_bits": p.rom_bits,
        "multipliers": p.multipliers,
        "multiplier_count": p.multiplier_count,
    }
