"""Cube-face selector and index divider: golden model and float64 reference.

Contract (shared with ``hdl/cube_face.py``)
-------------------------------------------
Inputs ``vx, vy, vz``: the components of a direction V (paper eq. 3-5; N' for the diffuse
cube, R for the specular and environment cubes), signed integers of ``in_width`` bits
(default 18, the ``RAY_MANT`` mantissa). Only ratios matter, so the block exponent of R
and any common factor such as 1/w are ignored.

Outputs: ``face`` unsigned 3 bits, in OpenGL's order 0 +X, 1 -X, 2 +Y, 3 -Y, 4 +Z, 5 -Z;
``s``, ``t`` signed in S1.C (C = ``coord_frac``, default 14: ``FACE_COORD``), the face
coordinates sc/|ma| and tc/|ma| in [-1, 1]; ``zero``, set for the zero vector only.

Face table (OpenGL cube maps, see ANCHORS.md "Cube maps"; ``FACE_TABLE``)::

    face  major   sc    tc
     +X    rx    -rz   -ry
     -X    rx    +rz   -ry
     +Y    ry    +rx   +rz
     -Y    ry    +rx   -rz
     +Z    rz    +rx   -ry
     -Z    rz    -rx   -ry

Major axis: the component of largest magnitude, ties broken z over y over x (the Vulkan
recommendation): Z if |z| >= |y| and |z| >= |x|, else Y if |y| >= |x|, else X. A
component >= 0 picks the positive face. The zero vector therefore gives +Z with
s = t = 0 and ``zero`` = 1 (the only vector with ``zero`` set).

Algorithm
---------
1. Magnitudes |vx|, |vy|, |vz| as unsigned ``in_width``-bit codes (|-2**(w-1)| =
   2**(w-1) still fits); compare; select |ma| and the two minor magnitudes |sc|, |tc|,
   and their output signs (the component's sign XOR the table's sign).
2. The reciprocal divider (``model/reciprocal.py``, input width = ``in_width``) gives
   1/|ma| ~= mant * 2**-F * 2**-shift with mant in UQ1.F (F = ``recip_frac``, 17).
3. |coord| = round_shift(|minor| * mant, F + shift - C): |minor| <= 2**(w-1) is at most
   18 bits unsigned, mant is F+1 <= 18 bits unsigned, so one 18x18 unsigned multiply per
   coordinate; the product is at most w + F + 1 bits (36 at the defaults).
   The shift amount is F + shift - C >= F - C >= 1, because the divider's ``shift`` is
   >= 0 for every Q >= 1 (it is 0 at most for Q = 1; at the defaults 1/1 is exactly
   2**F * 2**-F * 2**0) and F >= C + 1 is enforced by :class:`CubeFaceParams`; so there
   is always a rounding bit and never a left shift. It is at most F + w - C (31 at
   F = 17, w = 18, C = 4).
4. Clamp |coord| to 2**C (1.0): the documented saturation. Exactly |minor|/|ma| <= 1,
   but the reciprocal can be a little high, and at C = 16 a value of 1 + 2**-17 already
   rounds to 2**C + 1. At the defaults (reciprocal error <= 2**-17.9) no measured value
   needed the clamp; cheaper tables do (see below).
5. Apply the sign by negating the rounded magnitude, so rounding is symmetric:
   negating a minor component negates its coordinate bit-exactly.

The zero vector reaches the divider as Q = 0: its ``zero`` flag is the output flag, and
both minors are 0, so both products (and s, t) are 0 whatever the saturated mantissa.

Reciprocal parameters: the divider's own defaults (K = 9 index bits, 5 guard bits) fit
``in_width`` = 18 (a 14x8 multiplier, 512 x 36-bit ROM, 19,456 bits) and are kept, so
the table is the divider's. For narrower inputs K must be at most ``in_width`` - 1, so
the default is K = min(9, in_width - 1), and the guard bits default to the most (up to 5)
that keep the divider's slope operand within 18 bits (3 at in_width 4, 4 at 5).

Error (``accuracy``; in ulps of S1.C against the exact rational minor/|ma|, compared in
integers), measured:

* defaults (w = 18, C = 14), 10,329,506 coordinates: max 0.562 ulp, mean 0.224 ulp,
  correctly rounded 99.17%, no clamp engaged. Per sub-domain: top binade 0.557,
  |ma| <= 1024 with every minor 0.556, random 0.562. The error is the final rounding
  (<= 0.5 ulp) plus |coord| times the reciprocal's relative error (<= 2**-17.9).
* w = 11 and w = 14, every (minor, |ma|) pair (exhaustive): max 0.556 and 0.562 ulp.
* C = 16 (w = 18): max 0.747 ulp. K = 8 (9,984 ROM bits): 0.563; K = 7 (5,120): 0.645.
* Narrow inputs (for w <= 11 the measurement is exhaustive): with K <= w - 1 the
  divider's table has one entry per mantissa but keeps its minimax offset (half a
  segment's chord error), which dominates for small K. The 1-ulp target holds at C = 14
  for w >= 7; in general for C <= 9, 11, 12, 14, 15, 16 at w = 4, 5, 6, 7, 8, >= 9
  (w = 4 at C = 14: 27 ulp; there 4/4 gives 16357 * 2**-14 = 0.998).
* The clamp engages only with cheaper tables, e.g. w = 12, C = 16, K = 7 (121 of the
  measured coordinates; that configuration's max error is 1.10 ulp).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from model.formats import (
    DSP_OPERAND_BITS,
    FACE_COORD,
    RAY_MANT,
    RECIP_MANT,
    Fixed,
    check_width,
    round_shift,
)
from model.reciprocal import ReciprocalParams, reciprocal_model, reciprocal_unchecked

__all__ = [
    "AXES",
    "FACE_NAMES",
    "FACE_TABLE",
    "CubeFaceParams",
    "accuracy",
    "cube_face_model",
    "cube_face_reference",
    "edge_inputs",
    "random_inputs",
]

#: Face codes in OpenGL's order.
FACE_NAMES = ("+X", "-X", "+Y", "-Y", "+Z", "-Z")

#: For each face code: (major axis, s axis, s negated, t axis, t negated); axes 0 x, 1 y,
#: 2 z. sc = (-1)**s_neg * r[s_axis], tc = (-1)**t_neg * r[t_axis] (the OpenGL table).
FACE_TABLE = (
    (0, 2, True, 1, True),    # +X: (-rz, -ry)
    (0, 2, False, 1, True),   # -X: (+rz, -ry)
    (1, 0, False, 2, False),  # +Y: (+rx, +rz)
    (1, 0, False, 2, True),   # -Y: (+rx, -rz)
    (2, 0, False, 1, True),   # +Z: (+rx, -ry)
    (2, 0, True, 1, True),    # -Z: (-rx, -ry)
)

#: Input field names, in axis order x, y, z.
AXES = ("vx", "vy", "vz")


@dataclass(frozen=True)
class CubeFaceParams:
    """Widths of the cube-face selector (all validated on construction).

    in_width : bits of each signed input component, in [4, 18] (an 18-bit DSP operand).
    coord_frac : fraction bits C of the outputs s, t (S1.C, C + 2 bits), in [4, 16].
    recip_frac : fraction bits F of the reciprocal's mantissa, in [C + 1, 17]: at least
        one bit more than the coordinate, so the rounding shift F + shift - C is >= 1.
    recip_index_bits : K of the reciprocal table, in [1, in_width - 1]; None (default)
        means min(9, in_width - 1).
    recip_guard_bits : the table's guard bits, in [2, 8]; None (default) means the most,
        up to 5, that keep the reciprocal's multiplier within 18 bits.
    """

    in_width: int = RAY_MANT.width
    coord_frac: int = FACE_COORD.frac
    recip_frac: int = RECIP_MANT.frac
    recip_index_bits: int | None = None
    recip_guard_bits: int | None = None
    recip: ReciprocalParams = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        check_width("in_width", self.in_width, lo=4, hi=DSP_OPERAND_BITS)
        check_width("coord_frac", self.coord_frac, lo=4, hi=16)
        check_width("recip_frac", self.recip_frac, lo=self.coord_frac + 1,
                    hi=DSP_OPERAND_BITS - 1)
        k = self.recip_index_bits
        if k is None:
            k = min(9, self.in_width - 1)
            object.__setattr__(self, "recip_index_bits", k)
        check_width("recip_index_bits", k, lo=1, hi=self.in_width - 1)
        g = self.recip_guard_bits
        if g is None:
            # slope operand c1 is F + g + 1 - K bits (see ReciprocalParams.c1_bits)
            g = max(2, min(5, DSP_OPERAND_BITS - 1 + k - self.recip_frac))
            object.__setattr__(self, "recip_guard_bits", g)
        check_width("recip_guard_bits", g, lo=2, hi=8)
        # ReciprocalParams checks its multiplier against the DSP limit ("DSP limit").
        recip = ReciprocalParams(width=self.in_width, out_frac=self.recip_frac,
                                 index_bits=k, guard_bits=g)
        # (ReciprocalParams also refuses a table whose first slope overflows its field.)
        object.__setattr__(self, "recip", recip)

    @property
    def input_format(self) -> Fixed:
        return Fixed(self.in_width, 0, True)

    @property
    def coord_format(self) -> Fixed:
        return Fixed(self.coord_frac + 2, self.coord_frac, True)

    @property
    def mag_bits(self) -> int:
        """Bits of an unsigned magnitude |v| <= 2**(w-1)."""
        return self.in_width

    @property
    def product_bits(self) -> int:
        return self.mag_bits + self.recip_frac + 1

    @property
    def min_shift(self) -> int:
        """Smallest rounding shift F + shift - C (shift >= 0): always >= 1."""
        return self.recip_frac - self.coord_frac

    @property
    def max_shift(self) -> int:
        return self.recip_frac + self.recip.width - self.coord_frac

    @property
    def rom_bits(self) -> int:
        return self.recip.rom_bits

    @cached_property
    def table_arrays(self) -> tuple[np.ndarray, ...]:
        """FACE_TABLE as numpy columns, indexed by face code."""
        return tuple(np.array(col, dtype=np.int64) for col in zip(*FACE_TABLE, strict=True))


#: Per major axis (x, y, z): the s and t axes of its two faces (FACE_TABLE: they do
#: not depend on the major component's sign), and per face code the table's signs.
_MINOR_AXES = tuple((FACE_TABLE[2 * m][1], FACE_TABLE[2 * m][3]) for m in range(3))
assert all(FACE_TABLE[2 * m][1::2] == FACE_TABLE[2 * m + 1][1::2] for m in range(3))
_S_NEG = np.array([row[2] for row in FACE_TABLE])
_T_NEG = np.array([row[4] for row in FACE_TABLE])


def select_face(p: CubeFaceParams, inputs: dict) -> dict:
    """Stage 1: face, |ma|, the minor magnitudes and the output signs (integer arrays)."""
    v = [p.input_format.check_codes(np.asarray(inputs[a], dtype=np.int64), a) for a in AXES]
    return _select_face(v)


def _select_face(v: list[np.ndarray]) -> dict:
    """select_face of checked components: each output is picked by the two comparison
    results (z wins, else y wins, else x) from the component of the winning axis."""
    ax, ay, az = (np.abs(c) for c in v)
    z_wins = (az >= ay) & (az >= ax)
    y_wins = (ay >= ax) & ~z_wins

    def pick(cz, cy, cx):
        return np.where(z_wins, cz, np.where(y_wins, cy, cx))

    neg = pick(v[2], v[1], v[0]) < 0
    face = pick(4, 2, 0) + neg
    (sx, tx), (sy, ty), (sz, tz) = _MINOR_AXES
    sv, tv = pick(v[sz], v[sy], v[sx]), pick(v[tz], v[ty], v[tx])
    return {
        "face": face,
        "ma": pick(az, ay, ax),
        "ms": np.abs(sv),
        "mt": np.abs(tv),
        "s_neg": (sv < 0) ^ _S_NEG[face],
        "t_neg": (tv < 0) ^ _T_NEG[face],
    }


def scale_coordinate(p: CubeFaceParams, minor, mant, shift, neg) -> np.ndarray:
    """Stages 8-9: round(|minor| * mant / 2**(F + shift - C)), clamp to 1.0, sign."""
    prod = minor * mant
    mag = round_shift(prod, p.recip_frac + shift - p.coord_frac)
    mag = np.minimum(mag, 1 << p.coord_frac)
    return np.where(neg, -mag, mag)


def _scale_coordinate(p: CubeFaceParams, minor, mant, k, half, neg) -> np.ndarray:
    # |minor| * mant >= 0 and k >= 1, so round_shift is the half-up (x + 2**(k-1)) >> k
    mag = minor * mant
    mag += half
    mag >>= k
    np.minimum(mag, 1 << p.coord_frac, out=mag)
    return np.where(neg, -mag, mag)


def cube_face_model(p: CubeFaceParams, inputs: dict) -> dict:
    """Bit-exact outputs {"face", "s", "t", "zero"} for inputs {"vx", "vy", "vz"}."""
    v = [p.input_format.check_codes(np.asarray(inputs[a], dtype=np.int64), a) for a in AXES]
    return cube_face_unchecked(p, v)


def cube_face_unchecked(p: CubeFaceParams, v: list[np.ndarray]) -> dict:
    """cube_face_model of int64 components (vx, vy, vz) already known to be in range."""
    sel = _select_face(v)
    rec = reciprocal_unchecked(p.recip, sel["ma"])
    k = rec["shift"] + (p.recip_frac - p.coord_frac)
    half = (1 << k) >> 1
    s = _scale_coordinate(p, sel["ms"], rec["mant"], k, half, sel["s_neg"])
    t = _scale_coordinate(p, sel["mt"], rec["mant"], k, half, sel["t_neg"])
    return {"face": sel["face"], "s": s, "t": t, "zero": rec["zero"]}


def cube_face_reference(p: CubeFaceParams, inputs: dict) -> dict:
    """Ideal float64 result of the OpenGL table: {"face" (int), "s", "t" (float)}.

    The zero vector gives face +Z, s = t = 0.
    """
    x, y, z = (np.asarray(inputs[a], dtype=np.float64) for a in AXES)
    z_wins = (np.abs(z) >= np.abs(y)) & (np.abs(z) >= np.abs(x))
    y_wins = ~z_wins & (np.abs(y) >= np.abs(x))
    cases = [  # (condition, face, sc, tc, ma)
        (~z_wins & ~y_wins & (x >= 0), 0, -z, -y, x),
        (~z_wins & ~y_wins & (x < 0), 1, z, -y, x),
        (y_wins & (y >= 0), 2, x, z, y),
        (y_wins & (y < 0), 3, x, -z, y),
        (z_wins & (z >= 0), 4, x, -y, z),
        (z_wins & (z < 0), 5, -x, -y, z),
    ]
    face = np.zeros(x.shape, dtype=np.int64)
    s = np.zeros(x.shape)
    t = np.zeros(x.shape)
    for cond, f, sc, tc, ma in cases:
        safe = np.where(ma == 0, 1.0, np.abs(ma))
        face = np.where(cond, f, face)
        s = np.where(cond, sc / safe, s)
        t = np.where(cond, tc / safe, t)
    return {"face": face, "s": s, "t": t}


def random_inputs(p: CubeFaceParams, rng: np.random.Generator, n: int) -> dict:
    """Directions of every size: the three components share a random binade b in
    [0, w-1] and are uniform in [-2**b, 2**b); one vector in eight gets a tie (a copy
    of one component's magnitude, with a random sign, into another)."""
    w = p.in_width
    b = rng.integers(0, w, n)
    comps = [rng.integers(-(1 << 62), 1 << 62, n, dtype=np.int64) >> (62 - b)
             for _ in AXES]
    tie = rng.random(n) < 1 / 8
    src, dst = rng.integers(0, 3, n), rng.integers(0, 3, n)
    sign = rng.choice(np.array([-1, 1]), n)
    lo = -(1 << (w - 1))
    stacked = np.stack(comps)
    idx = np.arange(n)
    copied = sign * np.abs(stacked[src, idx])
    copied = np.where(copied > -lo - 1, lo, copied)  # +2**(w-1) does not fit: use -2**(w-1)
    stacked[dst, idx] = np.where(tie, copied, stacked[dst, idx])
    return {a: stacked[k] for k, a in enumerate(AXES)}


def edge_values(p: CubeFaceParams) -> list[int]:
    """Component values that make edge vectors in every combination."""
    w = p.in_width
    top = (1 << (w - 1)) - 1
    half = 1 << (w - 2)
    mags = sorted({1, 2, half - 1, half, half + 1, top - 1, top})
    return [0, -(1 << (w - 1))] + [s * m for m in mags for s in (1, -1)]


def edge_inputs(p: CubeFaceParams) -> dict:
    """Every triple of ``edge_values``: the zero vector, each axis alone (positive,
    negative, most negative), all kinds of ties with mixed signs, the most negative
    value in every component, minor = +-major and +-(major - 1), tiny vectors."""
    vals = np.array(edge_values(p), dtype=np.int64)
    grid = np.stack(np.meshgrid(vals, vals, vals, indexing="ij")).reshape(3, -1)
    return {a: grid[k].copy() for k, a in enumerate(AXES)}


def pair_vectors(p: CubeFaceParams, sc, tc, ma, rng: np.random.Generator) -> dict:
    """Vectors whose major magnitude is ``ma`` (>= 1) on z and whose face coordinates
    before division are (sc, tc), |sc|, |tc| <= ma.

    Z wins every tie, so the face is +Z (z = ma) or -Z (z = -ma), picked at random
    where both fit; ma = 2**(w-1) only fits as -Z. Face +Z has sc = x, tc = -y; -Z has
    sc = -x, tc = -y. A component of +2**(w-1) does not fit: there (only for
    ma = 2**(w-1) and a minor of -ma) the minor's sign is flipped, which is its mirror
    image (the sign is applied after rounding, bit-exactly symmetric).
    """
    top = 1 << (p.in_width - 1)
    ma = np.asarray(ma, dtype=np.int64)
    neg = (rng.random(ma.size) < 0.5) | (ma == top)
    x = np.where(neg, -sc, sc)
    y = -np.asarray(tc, dtype=np.int64)
    x = np.where(x == top, -top, x)
    y = np.where(y == top, -top, y)
    return {"vx": x, "vy": y, "vz": np.where(neg, -ma, ma)}


def accuracy_domain(p: CubeFaceParams, rng: np.random.Generator, n_random: int):
    """(sc, tc, ma, part) of the structured measurement; ``part`` names the sub-domain.

    0: every |ma| in [2**(w-2), 2**(w-1)] with minors 0, +-1, +-(ma-1), +-ma and ten
       random ones; 1: every |ma| in [1, min(1024, 2**(w-1))] with every minor in
       [-ma, ma]; 2: ``n_random`` log-uniform |ma| with uniform minors. These are the s
       minors; the t minor is an independent uniform minor of the same |ma|, so that
       every vector measures two coordinates.
    """
    w = p.in_width
    top = 1 << (w - 1)
    ma0 = np.arange(top >> 1, top + 1, dtype=np.int64)
    fixed = [np.zeros_like(ma0), np.ones_like(ma0), -np.ones_like(ma0),
             ma0 - 1, 1 - ma0, ma0, -ma0]
    rand0 = [rng.integers(-ma0, ma0 + 1) for _ in range(10)]
    sc0 = np.concatenate(fixed + rand0)
    ma0 = np.tile(ma0, len(fixed) + len(rand0))
    small = np.arange(1, min(1024, top) + 1, dtype=np.int64)
    ma1 = np.repeat(small, 2 * small + 1)
    start = np.repeat(np.cumsum(2 * small + 1) - (2 * small + 1), 2 * small + 1)
    sc1 = np.arange(ma1.size, dtype=np.int64) - start - ma1
    tc1 = rng.integers(-ma1, ma1 + 1)
    binade = rng.integers(0, w, n_random)
    ma2 = np.minimum((1 << binade) + (rng.integers(0, 1 << 62, n_random) & ((1 << binade) - 1)),
                     top)
    sc2 = rng.integers(-ma2, ma2 + 1)
    tc0 = rng.integers(-ma0, ma0 + 1)
    tc2 = rng.integers(-ma2, ma2 + 1)
    part = np.concatenate([np.full(ma0.size, 0), np.full(ma1.size, 1), np.full(ma2.size, 2)])
    return (np.concatenate([sc0, sc1, sc2]), np.concatenate([tc0, tc1, tc2]),
            np.concatenate([ma0, ma1, ma2]), part)


def coordinate_error_ulp_num(p: CubeFaceParams, code, minor, ma):
    """|code * 2**-C - minor/ma| in ulps, times ma (an exact integer)."""
    return np.abs(code * ma - (minor << p.coord_frac))


def accuracy(p: CubeFaceParams | None = None, *, n_random: int = 3_000_000,
             seed: int = 2024) -> dict:
    """Error of the model's s and t against exact minor/|ma|, over the structured domain
    of ``accuracy_domain`` (two coordinates per vector), compared in integers."""
    p = p or CubeFaceParams()
    rng = np.random.default_rng(seed)
    sc, tc, ma, part = accuracy_domain(p, rng, n_random)
    vec = pair_vectors(p, sc, tc, ma, rng)
    # the minors the vectors really carry (the mirror images of pair_vectors included)
    sc = np.where(vec["vz"] < 0, -vec["vx"], vec["vx"])
    tc = -vec["vy"]
    n = ma.size
    chunk = 1 << 20
    err_num = np.empty(2 * n, dtype=np.int64)
    codes = np.empty(2 * n, dtype=np.int64)
    clamped = 0
    for lo in range(0, n, chunk):
        hi = min(lo + chunk, n)
        piece = {a: vec[a][lo:hi] for a in AXES}
        out = cube_face_model(p, piece)
        assert np.all(out["face"] == np.where(piece["vz"] < 0, 5, 4))
        for j, (key, minor) in enumerate((("s", sc), ("t", tc))):
            code = out[key]
            err_num[2 * lo + j:2 * hi:2] = coordinate_error_ulp_num(p, code, minor[lo:hi],
                                                                    ma[lo:hi])
            codes[2 * lo + j:2 * hi:2] = code
        sel = select_face(p, piece)
        rec = reciprocal_model(p.recip, {"q": sel["ma"]})
        for minor in (sel["ms"], sel["mt"]):
            unclamped = round_shift(minor * rec["mant"],
                                    p.recip_frac + rec["shift"] - p.coord_frac)
            clamped += int(np.count_nonzero(unclamped > 1 << p.coord_frac))
    ma2 = np.repeat(ma, 2)
    part2 = np.repeat(part, 2)
    err_ulp = err_num / ma2.astype(np.float64)
    correct = 2 * err_num <= ma2  # within half an ulp (ties count as correct)
    worst = int(np.argmax(err_ulp))
    wv = worst // 2
    ulp = p.coord_format.ulp
    by_part = {}
    for k, name in enumerate(("|ma| in [2^(w-2), 2^(w-1)], 17 minors each",
                              "|ma| <= 1024, every minor", "random")):
        sel_k = part2 == k
        by_part[name] = {"coordinates": int(sel_k.sum()),
                         "max_err_ulp": float(err_ulp[sel_k].max()),
                         "mean_err_ulp": float(err_ulp[sel_k].mean())}
    return {
        "unit": "cube_face",
        "formats": {"vx": str(p.input_format), "vy": str(p.input_format),
                    "vz": str(p.input_format), "s": str(p.coord_format),
                    "t": str(p.coord_format), "face": "unsigned 3-bit",
                    "recip_mant": str(p.recip.mant_format)},
        "inputs": int(n),
        "coordinates": int(2 * n),
        "domain": (f"{n} vectors with major |ma| on z (+Z or -Z), two coordinates each: "
                   "every |ma| in [2^(w-2), 2^(w-1)] with minors 0, +-1, +-(ma-1), +-ma "
                   "and 10 random; every |ma| in [1, 1024] with every minor; "
                   f"{n_random} random log-uniform |ma| with uniform minors"),
        "max_err_ulp": float(err_ulp.max()),
        "mean_err_ulp": float(err_ulp.mean()),
        "max_abs_err": float(err_ulp.max() * ulp),
        "mean_abs_err": float(err_ulp.mean() * ulp),
        "worst_input": {a: int(vec[a][wv]) for a in AXES},
        "worst_coordinate": {"field": "st"[worst % 2], "minor": int((sc, tc)[worst % 2][wv]),
                             "ma": int(ma[wv]), "code": int(codes[worst])},
        "by_domain": by_part,
        "correctly_rounded_share": float(correct.mean()),
        "clamped": clamped,
        "recip_params": {"width": p.recip.width, "out_frac": p.recip.out_frac,
                         "index_bits": p.recip.index_bits, "guard_bits": p.recip.guard_bits},
        "rom_bits": p.rom_bits,
        "multipliers": [f"{p.recip.c1_bits}x{p.recip.dx_bits} unsigned (reciprocal)",
                        f"{p.mag_bits}x{p.recip_frac + 1} unsigned (s)",
                        f"{p.mag_bits}x{p.recip_frac + 1} unsigned (t)"],
    }
