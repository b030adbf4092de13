"""Reflected-ray unit: golden model and float64 reference.

Contract (shared with ``hdl/reflect.py``)
-----------------------------------------
Inputs ``nx, ny, nz`` (the normal after bump, N' = N + A P) and ``ex, ey, ez`` (the eye
vector E): signed integer codes of ``width`` bits (default 16, the ``VECTOR`` format
S1.14). Neither vector needs to be normalised. The unit is scale-free: it works on the
integer codes, and a common scale of N or of E only scales R.

The unit computes the paper's equation 3-4,

    R = 2 N (N.E) - (N.N) E,

the mirror image of E about N, scaled by |N|^2 (so |R| = |N|^2 |E|). Only the direction
of R is used downstream (the cube-face selector divides minor / |major|), so the result
leaves as block floating point: three signed mantissas sharing one exponent,

    R_exact ~= (rx, ry, rz) * 2**exp,

``rx, ry, rz`` signed ``out_width`` bits (default 18, ``RAY_MANT``), ``exp`` unsigned
``exp_bits``, in units of one input code cubed (2**-(3*frac) for inputs with ``frac``
fraction bits: 2**-42 for S1.14). The flag ``zero`` is set exactly when R == 0, which,
as |R| = |N|^2 |E|, happens only for N = 0 or E = 0 (N parallel or perpendicular to E
gives R = |N|^2 E or -|N|^2 E); then ``r`` = 0 and ``exp`` = 0.

Arithmetic: exact integers, then one rounding
---------------------------------------------
With w = ``width``, every component in [-2**(w-1), 2**(w-1) - 1]:

1. Products n_i * e_i in [-(2**(w-1))(2**(w-1) - 1), 2**(2w-2)]: signed 2w bits (the
   largest, 2**(2w-2), comes from (-2**(w-1))**2). Squares n_i**2 in [0, 2**(2w-2)]:
   unsigned 2w-1 bits.
2. d = N.E, |d| <= 3 * 2**(2w-2) < 2**(2w): signed 2w+1 bits (33 at w = 16).
   nn = N.N in [0, 3 * 2**(2w-2)]: unsigned 2w bits (32 at w = 16).
3. 2 n_i d and nn e_i need a second level of products, and d, nn are wider than one
   18-bit DSP operand. Each is split into limbs (:func:`operand_limbs`): a value of at
   most 18 bits is one limb; a wider one is a low limb of 17 bits, unsigned (so it also
   fits an 18-bit *signed* operand with a zero top bit), and a high limb of the rest,
   signed for d and unsigned for nn: d = d_hi * 2**17 + d_lo. At w = 16: d_hi 16 bits
   signed, nn_hi 15 bits unsigned; at w = 17 (the widest allowed): 18 and 17 bits.
   Then 2 n_i d = 2 (n_i d_hi) 2**17 + 2 n_i d_lo, exactly; likewise nn e_i.
4. R_i = 2 n_i d - nn e_i, exact. Its bound: |R_i| <= |R| = |N|^2 |E|
   <= 3 * 2**(2w-2) * sqrt(3) * 2**(w-1) = 3 sqrt(3) 2**(3w-3) < 2**(3w). So R_i fits
   signed 3w+1 bits (49 at w = 16) and |R_i| unsigned 3w bits; the bound is nearly
   reached (N = all -2**(w-1), E ~ 2**(w-1) (-1/2, 1, 1) gives |R_x| ~ 0.56 * 2**(3w)),
   so the largest exponent below does occur. The single terms stay inside the same
   range: |2 n_i d| <= 3 * 2**(3w-2), |nn e_i| <= 3 * 2**(3w-3).
5. The only rounding: A = max(|Rx|, |Ry|, |Rz|), s = max(0, bit_length(A) - (out_width
   - 2)), r_i = round_shift(R_i, s) (to nearest, ties away from zero, so symmetric:
   R(N, -E) = -R(N, E) bit for bit). A < 2**bit_length(A) gives |R_i| / 2**s <
   2**(out_width-2), so |r_i| <= 2**(out_width-2) after rounding: it fits signed
   out_width bits without saturation, and the largest component of a scaled result is
   at least 2**(out_width-3). ``exp`` = s is at most 3w - (out_width - 2) (32 at the
   defaults, 6 bits).

Error: each r_i * 2**exp is within half an output ulp (2**exp) of R_i; the direction
error is at most asin(sqrt(3)/2 / 2**(out_width-3)) (1.5e-3 degrees at out_width 18),
and 0 when exp = 0 (r is then R itself). See :func:`accuracy`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from model.formats import (
    DSP_OPERAND_BITS,
    RAY_MANT,
    VECTOR,
    Fixed,
    bit_length,
    check_width,
    round_shift_by,
)

__all__ = [
    "INPUT_FIELDS",
    "LIMB_BITS",
    "OUTPUT_FIELDS",
    "ReflectParams",
    "accuracy",
    "corner_grid",
    "edge_inputs",
    "operand_limbs",
    "random_inputs",
    "reflect_exact",
    "reflect_model",
    "reflect_reference",
    "reflect_value",
]

INPUT_FIELDS = ("nx", "ny", "nz", "ex", "ey", "ez")
OUTPUT_FIELDS = ("rx", "ry", "rz", "exp", "zero")

#: Low-limb width of a split multiplier operand: 17 unsigned bits also fit an 18-bit
#: signed DSP operand.
LIMB_BITS = DSP_OPERAND_BITS - 1


def operand_limbs(bits: int, signed: bool) -> tuple[tuple[int, int, bool], ...]:
    """How a ``bits``-wide multiplier operand is split: ``(lsb, width, signed)`` per limb.

    At most 18 bits: one limb, the value itself. Wider: the low ``LIMB_BITS`` bits
    unsigned, and the rest with the value's signedness, so value = hi * 2**17 + lo.
    """
    if bits <= DSP_OPERAND_BITS:
        return ((0, bits, signed),)
    hi = bits - LIMB_BITS
    if hi > DSP_OPERAND_BITS:
        raise ValueError(f"a {bits}-bit operand needs more than two limbs")
    return ((0, LIMB_BITS, False), (LIMB_BITS, hi, signed))


@dataclass(frozen=True)
class ReflectParams:
    """Widths of the reflected-ray unit (all validated on construction).

    width : bits of every component of N and E, in [4, 17]; 17 keeps every product's
        operands (components, and the limbs of N.E and N.N) within 18 bits.
    out_width : bits of each output mantissa rx, ry, rz (signed), in [8, 18], so that a
        mantissa feeds one 18-bit DSP operand downstream.
    """

    width: int = VECTOR.width
    out_width: int = RAY_MANT.width

    def __post_init__(self):
        check_width("width", self.width, lo=4, hi=17)
        check_width("out_width", self.out_width, lo=8, hi=DSP_OPERAND_BITS)

    @property
    def prod_bits(self) -> int:  # n_i * e_i, signed
        return 2 * self.width

    @property
    def sq_bits(self) -> int:  # n_i ** 2, unsigned
        return 2 * self.width - 1

    @property
    def d_bits(self) -> int:  # N.E, signed
        return 2 * self.width + 1

    @property
    def nn_bits(self) -> int:  # N.N, unsigned
        return 2 * self.width

    @property
    def d_limbs(self):
        return operand_limbs(self.d_bits, True)

    @property
    def nn_limbs(self):
        return operand_limbs(self.nn_bits, False)

    @property
    def r_bits(self) -> int:  # exact R_i, signed: |R_i| < 2**(3w)
        return 3 * self.width + 1

    @property
    def mag_bits(self) -> int:  # |R_i|, unsigned
        return 3 * self.width

    @property
    def keep_bits(self) -> int:  # magnitude bits a scaled result keeps
        return self.out_width - 2

    @property
    def max_exp(self) -> int:
        return max(0, self.mag_bits - self.keep_bits)

    @property
    def exp_bits(self) -> int:
        return max(1, self.max_exp.bit_length())

    @property
    def input_format(self) -> Fixed:
        # S1.(w-2): the VECTOR format at the default width; the unit only sees codes.
        return Fixed(self.width, self.width - (VECTOR.width - VECTOR.frac), True)

    @property
    def mant_format(self) -> Fixed:
        return Fixed(self.out_width, 0, True)

    @property
    def multipliers(self) -> list[str]:
        w = self.width

        def kind(bits, signed):
            return f"{bits} {'signed' if signed else 'unsigned'}"

        out = [f"3 x {w}x{w} signed (n_i*e_i)", f"3 x {w}x{w} signed (n_i^2)"]
        for name, other, limbs in (("d", "n_i", self.d_limbs), ("nn", "e_i", self.nn_limbs)):
            for lsb, bits, signed in limbs:
                out.append(f"3 x {w} signed x {kind(bits, signed)} "
                           f"({other}*{name}[{lsb + bits - 1}:{lsb}])")
        return out

    @property
    def multiplier_count(self) -> int:
        return 6 + 3 * (len(self.d_limbs) + len(self.nn_limbs))


def _vectors(p: ReflectParams, inputs: dict):
    fmt = p.input_format
    vals = [fmt.check_codes(np.asarray(inputs[k], dtype=np.int64), k) for k in INPUT_FIELDS]
    return vals[:3], vals[3:]


def reflect_exact(p: ReflectParams, inputs: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact (Rx, Ry, Rz) as int64 arrays (|R_i| < 2**(3w) <= 2**51), equation 3-4."""
    n, e = _vectors(p, inputs)
    return _exact(n, e)


def _exact(n, e):
    d = n[0] * e[0] + n[1] * e[1] + n[2] * e[2]
    nn = n[0] * n[0] + n[1] * n[1] + n[2] * n[2]
    return tuple(2 * ni * d - nn * ei for ni, ei in zip(n, e, strict=True))


def _bit_length(a: np.ndarray) -> np.ndarray:
    # a < 2**51 is exact in float64, so frexp's exponent is the bit length (0 for 0).
    return bit_length(a)


def reflect_model(p: ReflectParams, inputs: dict) -> dict:
    """Bit-exact {"rx", "ry", "rz", "exp", "zero"} for integer input arrays."""
    r = reflect_exact(p, inputs)
    a = np.maximum(np.maximum(np.abs(r[0]), np.abs(r[1])), np.abs(r[2]))
    assert a.size == 0 or a.max() < (1 << p.mag_bits)
    return _scaled(p, r, a)


def reflect_unchecked(p: ReflectParams, inputs: dict) -> dict:
    """reflect_model of int64 inputs already known to be in range."""
    r = _exact([inputs[k] for k in INPUT_FIELDS[:3]], [inputs[k] for k in INPUT_FIELDS[3:]])
    a = np.maximum(np.maximum(np.abs(r[0]), np.abs(r[1])), np.abs(r[2]))
    return _scaled(p, r, a)


def _scaled(p: ReflectParams, r, a) -> dict:
    s = np.maximum(_bit_length(a) - p.keep_bits, 0)
    # s <= max_exp = 3w - (out_width - 2) <= 54 - 2: one 2**s for the three roundings
    assert p.max_exp <= 62
    pow2 = 1 << s
    out = {k: round_shift_by(ri, s, pow2) for k, ri in zip(("rx", "ry", "rz"), r, strict=True)}
    out["exp"] = s
    out["zero"] = (a == 0).astype(np.int64)
    return out


def reflect_value(p: ReflectParams, out: dict) -> np.ndarray:
    """The vector a model or hardware output stands for, (n, 3) float64, in input units."""
    scale = np.ldexp(1.0, np.asarray(out["exp"], dtype=np.int64))
    return np.stack([np.asarray(out[k], dtype=np.float64) * scale
                     for k in ("rx", "ry", "rz")], axis=-1)


def reflect_reference(p: ReflectParams, inputs: dict) -> np.ndarray:
    """R = 2 N (N.E) - (N.N) E in float64, (n, 3), from the same integer codes.

    Every intermediate is an integer below 2**53 (products < 2**34, |R_i| < 2**51), so
    this float64 R is exact; only its direction is meaningful downstream.
    """
    n = np.stack([np.asarray(inputs[k], dtype=np.float64) for k in INPUT_FIELDS[:3]], -1)
    e = np.stack([np.asarray(inputs[k], dtype=np.float64) for k in INPUT_FIELDS[3:]], -1)
    d = np.sum(n * e, axis=-1, keepdims=True)
    nn = np.sum(n * n, axis=-1, keepdims=True)
    return 2.0 * n * d - nn * e


def random_inputs(p: ReflectParams, rng: np.random.Generator, n: int) -> dict:
    """Uniform codes over the full range, each vector (N and E apart) with probability
    1/2 scaled down by a random 2**-k, k in [1, width-2], so that every exponent and
    small vectors occur."""
    w = p.width
    lo, hi = p.input_format.min_code, p.input_format.max_code + 1
    out = {}
    kn = np.where(rng.random(n) < 0.5, 0, rng.integers(1, w - 1, n))
    ke = np.where(rng.random(n) < 0.5, 0, rng.integers(1, w - 1, n))
    for names, k in ((INPUT_FIELDS[:3], kn), (INPUT_FIELDS[3:], ke)):
        for name in names:
            out[name] = rng.integers(lo, hi, n, dtype=np.int64) >> k  # floor keeps range
    return out


def _special_vectors(p: ReflectParams) -> list[tuple[int, int, int]]:
    mn, mx = p.input_format.min_code, p.input_format.max_code
    vecs = {(0, 0, 0), (mn, mn, mn), (mx, mx, mx), (1, 1, 1), (-1, -1, -1), (1, -1, 1),
            (mx, mx, 0), (mx, -mx, 0), (0, mx, mn), (mn, 1, -1), (3, -2, 1)}
    for axis in range(3):
        for v in (mn, mx, -mx, 1, -1):
            vec = [0, 0, 0]
            vec[axis] = v
            vecs.add(tuple(vec))
    for bits in range(8):  # every min/max mix per component
        vecs.add(tuple(mx if bits >> k & 1 else mn for k in range(3)))
    return sorted(vecs)


def _pairs(vecs_n, vecs_e) -> dict:
    pairs = [(a, b) for a in vecs_n for b in vecs_e]
    cols = np.array([a + b for a, b in pairs], dtype=np.int64).reshape(-1, 6)
    return {k: cols[:, j].copy() for j, k in enumerate(INPUT_FIELDS)}


def edge_inputs(p: ReflectParams) -> dict:
    """Every pair (N, E) of special vectors: zero, all most negative / most positive,
    single-axis, min/max mixes, tiny (+-1); this includes N = E, N = -E, N parallel to E
    at other scales, and perpendicular pairs."""
    vecs = _special_vectors(p)
    return _pairs(vecs, vecs)


def corner_grid(p: ReflectParams) -> dict:
    """Every pair of vectors with components in {min, -max, -1, 0, 1, max} (46,656)."""
    mn, mx = p.input_format.min_code, p.input_format.max_code
    vals = (mn, -mx, -1, 0, 1, mx)
    vecs = [(a, b, c) for a in vals for b in vals for c in vals]
    return _pairs(vecs, vecs)


def _errors(p: ReflectParams, inputs: dict) -> dict:
    out = reflect_model(p, inputs)
    exact = np.stack(reflect_exact(p, inputs), axis=-1)
    r = np.stack([out[k] for k in ("rx", "ry", "rz")], axis=-1)
    s = out["exp"][:, None]
    # |r * 2**s - R| in units of 2**s, exactly in integers (< 2**52)
    err_num = np.abs((r << s) - exact)
    ulp_err = err_num / np.ldexp(1.0, s)
    live = out["zero"] == 0
    ref = reflect_reference(p, inputs)
    rf = r.astype(np.float64)
    # the angle from the cross and dot products: accurate also for tiny angles
    cross = np.linalg.norm(np.cross(rf, ref), axis=-1)
    dot = np.sum(rf * ref, axis=-1)
    angle = np.where(live, np.degrees(np.arctan2(cross, dot)), 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        unit_r = rf / np.linalg.norm(rf, axis=-1, keepdims=True)
        unit_ref = ref / np.linalg.norm(ref, axis=-1, keepdims=True)
    dir_err = np.where(live, np.linalg.norm(unit_r - unit_ref, axis=-1), 0.0)
    return {"out": out, "ulp_err": ulp_err, "angle": angle, "dir_err": dir_err,
            "live": live, "major": np.max(np.abs(r), axis=-1)}


def accuracy(p: ReflectParams | None = None, n: int = 1 << 20, seed: int = 2024) -> dict:
    """Error of the model against the exact R over ``n`` random inputs plus the edges.

    ``*_err_ulp``: per component, |r_i 2**exp - R_i| / 2**exp. ``*_abs_err``: distance
    between the unit vectors r/|r| and R/|R| (about the angle in radians). Angles in
    degrees. ``output_range_used``: largest |r_i| over 2**(out_width-1).
    """
    p = p or ReflectParams()
    rnd = random_inputs(p, np.random.default_rng(seed), n)
    edges = edge_inputs(p)
    inputs = {k: np.concatenate([edges[k], rnd[k]]) for k in INPUT_FIELDS}
    m = _errors(p, inputs)
    out, live = m["out"], m["live"]
    scaled = live & (out["exp"] > 0)
    worst = int(np.argmax(m["angle"]))
    half = 1 << (p.out_width - 3)
    return {
        "unit": "reflect",
        "formats": {**{k: str(p.input_format) for k in INPUT_FIELDS},
                    **{k: str(p.mant_format) for k in ("rx", "ry", "rz")},
                    "exp": f"unsigned {p.exp_bits}-bit", "zero": "1-bit flag"},
        "inputs": int(live.size),
        "domain": (f"{len(edges['nx'])} edge pairs (N, E) + {n} random (uniform codes,"
                   f" N and E each scaled by 2^-k, k in [1, w-2], half the time)"),
        "max_err_ulp": float(m["ulp_err"].max()),
        "mean_err_ulp": float(m["ulp_err"].mean()),
        "max_abs_err": float(m["dir_err"].max()),
        "mean_abs_err": float(m["dir_err"].mean()),
        "max_angle_deg": float(m["angle"].max()),
        "mean_angle_deg": float(m["angle"][live].mean()),
        "angle_bound_deg": float(np.degrees(np.arcsin(np.sqrt(3) / 2 / half))),
        "worst_input": {k: int(inputs[k][worst]) for k in INPUT_FIELDS},
        "exact_share": float(np.mean(out["exp"] == 0)),
        "zero_count": int(np.sum(~live)),
        "exp_range": [int(out["exp"].min()), int(out["exp"].max())],
        "max_exp_possible": p.max_exp,
        "output_range_used": float(m["major"].max() / (1 << (p.out_width - 1))),
        "min_major_scaled": int(m["major"][scaled].min()) if scaled.any() else None,
        "multipliers": p.multipliers,
        "multiplier_count": p.multiplier_count,
        "rom_bits": 0,
    }
