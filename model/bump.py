"""Bump engine: golden model, bump-map memory organisation and float64 reference.

Contract (shared with ``hdl/bump.py``)
--------------------------------------
Inputs per fragment: ``s``, ``t`` (bump-map coordinates, TEXCOORD S4.13, in map
repeats: the map wraps); ``nx``, ``ny``, ``nz`` (the interpolated normal N, VECTOR
S1.14: F = ``vector_frac`` fraction bits, F + 2 bits signed); the per-triangle bump
matrix ``a00, a10, a20`` (column 0, multiplies du) and ``a01, a11, a21`` (column 1,
multiplies dv), BUMP_MATRIX S1.14 (M = ``matrix_frac``, M + 2 bits signed);
``material`` (3 bits unsigned).
Outputs: ``nx``, ``ny``, ``nz`` = N' (VECTOR, saturating) and ``bump_clamped`` (1 when
any component of N' saturated).

    N' = N + A (du, dv)^T,   N'_r = N_r + a_r0 du + a_r1 dv     (paper eq. 3-1/3-2)

Per-frame state, one record per material index 0..7 (``model.texture_sampler``'s
layout): ``enable`` (the material has a bump map) and ``bilinear`` (1) or nearest (0).
Without a bump map N' = N exactly and ``bump_clamped`` = 0.

Bump map: ``map_width`` x ``map_height`` texels (powers of two, default 256 x 256), each
(du, dv) in BUMP S0.7 (int8 codes, value code / 128, in [-1, 1)); texel (i, j) is
``bump_map[j, i]`` (column from s, row from t, row 0 at t = 0).

Addressing and filtering
------------------------
Exactly the texture sampler's (``model/texture_sampler.py``: wrap, texel centres at
half-integers, x = s * W - 0.5; nearest = the texel containing s * W; the same exact
two-lerp bilinear sum), applied to du and dv (signed channels), except the weights:

* Wb = ``weight_bits`` = min(``subtexel_bits``, C - log2(max(W, H))) with
  ``subtexel_bits`` at most 5 (default 5). That is every bit TEXCOORD has at 256 texels
  (13 - 8 = 5), and it keeps the filtered perturbation D (8 + 2 Wb bits) one 18-bit DSP
  operand, so A D is exact with one multiplier per product (more weight bits would need
  two-limb products: 12 multipliers instead of 6). Smaller maps have more coordinate
  bits than 5; the coordinate is then rounded to Wb bits (half up on the wrapped code,
  as in the texture sampler).

Arithmetic (exact, one rounding)
--------------------------------
D_c = sum_ij d_ij wx_i wy_j (exact, 7 + 2 Wb fraction bits, |D_c| <= 2**(7+2Wb)).
With G = M + 7 + 2 Wb (31 at the defaults):

    S_r = N_r * 2**(G - F) + a_r0 * D_0 + a_r1 * D_1      (exact, G fraction bits)
    N'_r = saturate(round(S_r / 2**(G - F)))              (to nearest, ties away from 0)

|N| < 2, |a| <= 2, |d| <= 1, so |S_r| <= 6: G + 4 bits signed (35 at the defaults); the
rounded value has F + 4 bits and saturates to [-2**(F+1), 2**(F+1) - 1] (the VECTOR
range [-2, 2)). G - F >= 1 always (M >= 8, F <= 16, Wb >= 1).
Error: at most 0.5 ulp of 2**-F against float64 N + A (du, dv) with (du, dv) filtered
bilinearly in float64 from the same texels at the same (sub-texel) coordinate, clipped
to the VECTOR range; at the defaults the weights are exact, so that is also the error
against the ideal coordinate.

Measured (``accuracy``, random bump map with an extreme row, every s and every t code of
one repeat plus random fragments, N and A uniform in [-1, 1] and one in four over the
whole code range, 2.36M components): at 256 x 256 max 0.5 ulp, mean 0.24 ulp, 7.8% of
fragments saturated (the full-range quarter); nearest also 0.5 ulp. At 16 x 16 (the
coordinate's 9 fraction bits rounded to 5): 0.5 ulp at the sub-texel grid, and up to
2134 ulp (0.13) against the exact coordinate with full-range |A| up to 2 and du jumping
by up to 2 between texels: that is the 5-bit sub-texel grid, not the arithmetic.

Memory organisation (``bump_banks``)
------------------------------------
As the texture map: four banks by texel parity, bank k = px + 2 py, address
Cat(i >> 1, j >> 1) ((log2 W - 1) + (log2 H - 1) bits, W H / 4 words); data 16 bits,
du (two's complement) in bits 0-7, dv in bits 8-15. 256 x 256: 4 x 16384 x 16 bits
(1 Mbit).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from model.formats import (
    BUMP,
    BUMP_MATRIX,
    TEXCOORD,
    VECTOR,
    Fixed,
    check_width,
    round_shift,
)
from model.texture_sampler import (
    ALL_BILINEAR,
    ALL_NEAREST,
    MATERIALS,
    bilinear_reference,
    bilinear_sum,
    check_material,
    check_state,
    edge_coordinates,
    footprint,
    material_map_name,
    material_state,
    parity_banks,
    power_of_two_bits,
    wrap_footprint,
    wrap_nearest,
)

__all__ = [
    "MATRIX_FIELDS",
    "NORMAL_FIELDS",
    "BumpParams",
    "accuracy",
    "bump_banks",
    "bump_map",
    "bump_model",
    "bump_reference",
    "bump_state",
    "edge_inputs",
    "perturbation_reference",
    "random_bump_map",
    "random_inputs",
]

NORMAL_FIELDS = ("nx", "ny", "nz")
#: a_rc: row r (x, y, z) and column c (0: du, 1: dv), in the fragment's field order.
MATRIX_FIELDS = ("a00", "a10", "a20", "a01", "a11", "a21")


@dataclass(frozen=True)
class BumpParams:
    """Widths and bump-map size of the bump engine (validated on construction).

    coord_width, coord_frac : format of s and t (signed, C fraction bits), as the texture
        sampler's: coord_width in [2, 24], coord_frac in [2, coord_width - 1] (18, 13).
    map_width, map_height : texels, powers of two in [2, 2**(C - 1)] (256 x 256).
    subtexel_bits : most bilinear weight bits, in [1, 5] (default 5; 5 keeps the
        filtered (du, dv), 8 + 2 Wb bits, one 18-bit DSP operand).
    vector_frac : fraction bits F of N and N' (S1.F), in [8, 16] (default 14, VECTOR).
    matrix_frac : fraction bits M of the matrix (S1.M), in [8, 16] (default 14,
        BUMP_MATRIX).
    """

    coord_width: int = TEXCOORD.width
    coord_frac: int = TEXCOORD.frac
    map_width: int = 256
    map_height: int = 256
    subtexel_bits: int = 5
    vector_frac: int = VECTOR.frac
    matrix_frac: int = BUMP_MATRIX.frac

    def __post_init__(self):
        check_width("coord_width", self.coord_width, lo=2, hi=24)
        check_width("coord_frac", self.coord_frac, lo=2, hi=self.coord_width - 1)
        power_of_two_bits("map_width", self.map_width, lo=1, hi=self.coord_frac - 1)
        power_of_two_bits("map_height", self.map_height, lo=1, hi=self.coord_frac - 1)
        check_width("subtexel_bits", self.subtexel_bits, lo=1, hi=5)
        check_width("vector_frac", self.vector_frac, lo=8, hi=16)
        check_width("matrix_frac", self.matrix_frac, lo=8, hi=16)

    @property
    def nx(self) -> int:
        return self.map_width.bit_length() - 1

    @property
    def ny(self) -> int:
        return self.map_height.bit_length() - 1

    @property
    def weight_bits(self) -> int:  # Wb
        return min(self.subtexel_bits, self.coord_frac - max(self.nx, self.ny))

    @property
    def coord_format(self) -> Fixed:
        return Fixed(self.coord_width, self.coord_frac, True)

    @property
    def vector_format(self) -> Fixed:
        return Fixed(self.vector_frac + 2, self.vector_frac, True)

    @property
    def matrix_format(self) -> Fixed:
        return Fixed(self.matrix_frac + 2, self.matrix_frac, True)

    @property
    def perturbation_bits(self) -> int:
        """Bits of the filtered D (signed, 7 + 2 Wb fraction bits)."""
        return BUMP.width + 2 * self.weight_bits

    @property
    def product_frac(self) -> int:  # G
        return self.matrix_frac + BUMP.frac + 2 * self.weight_bits

    @property
    def round_bits(self) -> int:
        """Bits dropped by the one rounding, G - F."""
        return self.product_frac - self.vector_frac

    @property
    def product_bits(self) -> int:
        """a x D: |.| <= 2**(M+1) 2**(7+2Wb), which needs M + 10 + 2 Wb bits signed."""
        return self.matrix_format.width + self.perturbation_bits

    @property
    def sum_bits(self) -> int:
        return self.product_frac + 4  # |S| <= 6

    @property
    def addr_bits(self) -> int:
        return self.nx + self.ny - 2

    @property
    def word_bits(self) -> int:
        return 2 * BUMP.width

    @property
    def map_bits(self) -> int:
        return self.map_width * self.map_height * self.word_bits

    @property
    def multipliers(self) -> list[str]:
        w = self.weight_bits
        return ([f"9x{w} signed x unsigned (x lerp)"] * 4
                + [f"{9 + w}x{w} signed x unsigned (y lerp)"] * 2
                + [f"{self.matrix_format.width}x{self.perturbation_bits} signed (a x D)"] * 6)


def bump_banks(bump_map) -> list[list[int]]:
    """The four bank contents of a bump map (H, W, 2) of int8 codes:
    (du & 0xff) | (dv & 0xff) << 8."""
    bm = np.asarray(bump_map)
    if bm.ndim != 3 or bm.shape[2] != 2:
        raise ValueError(f"a bump map is an (H, W, 2) array, not shape {bm.shape}")
    BUMP.check_codes(bm, "bump map")
    bm = bm.astype(np.int64)
    return parity_banks((bm[..., 0] & 0xFF) | ((bm[..., 1] & 0xFF) << 8))


def check_bump_map(p: BumpParams, bump_map) -> np.ndarray:
    bm = np.asarray(bump_map)
    want = (p.map_height, p.map_width, 2)
    if bm.shape != want:
        raise ValueError(f"bump map has shape {bm.shape}, the engine was built for {want}")
    return BUMP.check_codes(bm, "bump map").astype(np.int64)


def _check_inputs(p: BumpParams, inputs: dict):
    s = p.coord_format.check_codes(np.asarray(inputs["s"], dtype=np.int64), "s")
    t = p.coord_format.check_codes(np.asarray(inputs["t"], dtype=np.int64), "t")
    n = [p.vector_format.check_codes(np.asarray(inputs[k], dtype=np.int64), k)
         for k in NORMAL_FIELDS]
    a = {k: p.matrix_format.check_codes(np.asarray(inputs[k], dtype=np.int64), k)
         for k in MATRIX_FIELDS}
    return s, t, n, a, check_material(inputs["material"])


def bump_model(p: BumpParams, inputs: dict, state: dict, bump_map) -> dict:
    """Bit-exact {"nx", "ny", "nz", "bump_clamped"} (see the module docstring)."""
    s, t, n, a, mat = _check_inputs(p, inputs)
    prep = bump_prepare(p, state, bump_map)
    return _bump(p, s, t, n, a, mat, prep)


def bump_prepare(p: BumpParams, state: dict, bump_map) -> dict:
    """The per-frame part of the model: state and map validated, each component of the
    map as one flat int64 array indexed by (j << nx) | i."""
    enable, bilinear = check_state(state)
    bm = check_bump_map(p, bump_map)
    return {"enable": enable, "bilinear": bilinear,
            "channels": [np.ascontiguousarray(bm[..., c]).reshape(-1) for c in (0, 1)]}


def bump_unchecked(p: BumpParams, inputs: dict, prep: dict) -> dict:
    """bump_model of int64 inputs already known to be in range, with the frame's
    :func:`bump_prepare`; the map is only read where the material enables it (the
    others keep N, unflagged)."""
    mat = inputs["material"]
    on = prep["enable"][mat] == 1
    count = int(np.count_nonzero(on))
    fields = ("s", "t", *NORMAL_FIELDS, *MATRIX_FIELDS)
    if count == on.size:
        v = [inputs[k] for k in fields]
        return _bump(p, v[0], v[1], v[2:5], dict(zip(MATRIX_FIELDS, v[5:], strict=True)),
                     mat, prep)
    if not count:
        out = {name: inputs[name] for name in NORMAL_FIELDS}
        out["bump_clamped"] = np.zeros(on.shape, dtype=np.int64)
        return out
    out = {name: inputs[name].copy() for name in NORMAL_FIELDS}
    out["bump_clamped"] = np.zeros(on.shape, dtype=np.int64)
    sel = np.flatnonzero(on)
    v = [inputs[k][sel] for k in fields]
    sub = _bump(p, v[0], v[1], v[2:5], dict(zip(MATRIX_FIELDS, v[5:], strict=True)),
                mat[sel], prep)
    for name in out:
        out[name][sel] = sub[name]
    return out


def _bump(p: BumpParams, s, t, n, a, mat, prep: dict) -> dict:
    enable, bilinear = prep["enable"], prep["bilinear"]
    i0, j0, fx, fy = footprint(p, s, t, bilinear[mat])
    i1 = (i0 + 1) & (p.map_width - 1)
    j1 = (j0 + 1) & (p.map_height - 1)
    # flat addresses (j, i) of the four corners
    row0, row1 = j0 << p.nx, j1 << p.nx
    corners = (row0 | i0, row0 | i1, row1 | i0, row1 | i1)
    d = [bilinear_sum(*(ch.take(c) for c in corners), fx, fy, p.weight_bits)
         for ch in prep["channels"]]
    on = enable[mat] == 1
    out = {}
    clamped = np.zeros(s.shape, dtype=bool)
    fmt = p.vector_format
    for r, name in enumerate(NORMAL_FIELDS):
        total = ((n[r] << p.round_bits) + a[f"a{r}0"] * d[0] + a[f"a{r}1"] * d[1])
        code = round_shift(total, p.round_bits)
        sat = np.minimum(np.maximum(code, fmt.min_code), fmt.max_code)  # np.clip
        out[name] = np.where(on, sat, n[r])
        clamped |= on & (sat != code)  # saturate's flag: the clip changed the code
    out["bump_clamped"] = clamped.astype(np.int64)
    return out


def perturbation_reference(p: BumpParams, inputs: dict, bilinear, bump_map, *,
                           quantised: bool = False):
    """Float64 (du, dv) per fragment: bilinear at x = s W - 0.5 (``quantised``: at the
    coordinate rounded to the sub-texel grid), or the nearest texel."""
    s = np.asarray(inputs["s"], dtype=np.int64)
    t = np.asarray(inputs["t"], dtype=np.int64)
    bm = check_bump_map(p, bump_map)
    if quantised:
        i0, fu = wrap_footprint(s, p.coord_frac, p.nx, p.weight_bits)
        j0, fv = wrap_footprint(t, p.coord_frac, p.ny, p.weight_bits)
        x = i0 + fu / float(1 << p.weight_bits)
        y = j0 + fv / float(1 << p.weight_bits)
    else:
        x = p.coord_format.to_float(s) * p.map_width - 0.5
        y = p.coord_format.to_float(t) * p.map_height - 0.5
    bil = bilinear_reference(bm, x, y, wrap=True)
    near = bm[wrap_nearest(t, p.coord_frac, p.ny), wrap_nearest(s, p.coord_frac, p.nx)]
    d = np.where((np.asarray(bilinear) == 1)[:, None], bil, near)
    return d[:, 0] * BUMP.ulp, d[:, 1] * BUMP.ulp


def bump_reference(p: BumpParams, inputs: dict, state: dict, bump_map, *,
                   quantised: bool = False) -> dict:
    """Float64 N' = N + A (du, dv) (values, not codes), clipped to the VECTOR range; N
    itself for a material without a bump map."""
    _, _, n, a, mat = _check_inputs(p, inputs)
    enable, bilinear = check_state(state)
    du, dv = perturbation_reference(p, inputs, bilinear[mat], bump_map, quantised=quantised)
    fmt = p.vector_format
    lo, hi = fmt.min_code * fmt.ulp, fmt.max_code * fmt.ulp
    out = {}
    for r, name in enumerate(NORMAL_FIELDS):
        nr = fmt.to_float(n[r])
        val = (nr + p.matrix_format.to_float(a[f"a{r}0"]) * du
               + p.matrix_format.to_float(a[f"a{r}1"]) * dv)
        out[name] = np.where(enable[mat] == 1, np.clip(val, lo, hi), nr)
    return out


def bump_state(scene, materials=None) -> dict:
    """Per-material state from a Scene: enable = has a bump map, bilinear = its filter."""
    return material_state(scene, "bump", materials)


def bump_map(scene, materials=None):
    """The one bump map (H, W, 2) int8 the materials use, or None."""
    name = material_map_name(scene, "bump", materials)
    return None if name is None else np.asarray(scene.bump_maps[name])


def random_bump_map(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    """Uniform int8 (du, dv), with the first row alternating -128 / 127 (extremes)."""
    bm = rng.integers(-128, 128, (height, width, 2), dtype=np.int64)
    bm[0, ::2] = -128
    bm[0, 1::2] = 127
    return bm.astype(np.int8)


def random_inputs(p: BumpParams, rng: np.random.Generator, n: int) -> dict:
    """Coordinates as the texture sampler's; N and A uniform over [-1, 1] (the usual
    case: unit normals, amplitude up to 1), and one fragment in four with N and A
    uniform over their whole code ranges (saturation); random materials."""
    fmt = p.coord_format
    near = min(2 << p.coord_frac, fmt.max_code)

    def coord():
        return np.where(rng.random(n) < 0.5, rng.integers(fmt.min_code, fmt.max_code + 1, n),
                        rng.integers(-near, near, n))

    wide = rng.random(n) < 0.25

    def comp(f: Fixed):
        one = 1 << f.frac
        return np.where(wide, rng.integers(f.min_code, f.max_code + 1, n),
                        rng.integers(-one, one + 1, n))

    out = {"s": coord(), "t": coord()}
    out |= {k: comp(p.vector_format) for k in NORMAL_FIELDS}
    out |= {k: comp(p.matrix_format) for k in MATRIX_FIELDS}
    out["material"] = rng.integers(0, MATERIALS, n)
    return out


def edge_inputs(p: BumpParams) -> dict:
    """Every pair of edge coordinates (0, +-1, texel centres and edges, wrap boundaries,
    range ends, sub-texel rounding ties), with N and A cycling through extreme codes
    (0, +-1.0, the most negative, the largest) at different strides, so that every
    component meets every extreme and the saturation of N' on both sides occurs; the
    materials cycle too."""
    cs = np.array(edge_coordinates(p.coord_frac, p.coord_width, p.nx, p.weight_bits))
    ct = np.array(edge_coordinates(p.coord_frac, p.coord_width, p.ny, p.weight_bits))
    s, t = (g.reshape(-1) for g in np.meshgrid(cs, ct, indexing="ij"))
    k = np.arange(s.size, dtype=np.int64)
    out = {"s": s, "t": t}

    def extremes(f: Fixed):
        one = 1 << f.frac
        return np.array([0, f.max_code, f.min_code, one, -one, 1, -1, one >> 1])

    for r, name in enumerate(NORMAL_FIELDS):
        e = extremes(p.vector_format)
        out[name] = e[(k // (r + 1)) % e.size]
    for c, name in enumerate(MATRIX_FIELDS):
        e = extremes(p.matrix_format)
        out[name] = e[(k // (c + 2) + c) % e.size]
    out["material"] = k % MATERIALS
    return out


def _measurement_inputs(p: BumpParams, rng: np.random.Generator, repeats: int,
                        n_random: int) -> dict:
    """Every s code of one repeat (with ``repeats`` random t), the same for t, and
    ``n_random`` random fragments; N and A as ``random_inputs``; material 0."""
    period = np.arange(1 << p.coord_frac, dtype=np.int64)
    s0 = np.tile(period, repeats)
    t0 = rng.integers(0, 1 << p.coord_frac, s0.size)
    m = 2 * s0.size + n_random
    out = random_inputs(p, rng, m)
    out["s"] = np.concatenate([s0, t0, out["s"][2 * s0.size:]])
    out["t"] = np.concatenate([t0, s0, out["t"][2 * s0.size:]])
    out["material"] = np.zeros(m, dtype=np.int64)
    return out


def _errors_ulp(p, inputs, state, bm, quantised=False):
    out = bump_model(p, inputs, state, bm)
    ref = bump_reference(p, inputs, state, bm, quantised=quantised)
    ulp = p.vector_format.ulp
    err = np.concatenate([np.abs(out[k] * ulp - ref[k]) / ulp for k in NORMAL_FIELDS])
    return err, out


def accuracy(p: BumpParams | None = None, *, seed: int = 2024) -> dict:
    """Error of N' in ulps of 2**-F against float64 N + A (du, dv), (du, dv) filtered
    bilinearly in float64 from the same texels at the exact coordinate s W - 0.5 (and,
    at 16 x 16 texels, at the sub-texel grid too); nearest against the float nearest."""
    p = p or BumpParams()
    rng = np.random.default_rng(seed)
    bm = random_bump_map(rng, p.map_height, p.map_width)
    inputs = _measurement_inputs(p, rng, 32, 1 << 18)
    n = inputs["s"].size
    err, out = _errors_ulp(p, inputs, ALL_BILINEAR, bm)
    worst = int(np.argmax(err)) % n
    near_err, _ = _errors_ulp(p, inputs, ALL_NEAREST, bm)
    small = BumpParams(coord_width=p.coord_width, coord_frac=p.coord_frac, map_width=16,
                       map_height=16, subtexel_bits=p.subtexel_bits,
                       vector_frac=p.vector_frac, matrix_frac=p.matrix_frac)
    sbm = random_bump_map(rng, 16, 16)
    sin = _measurement_inputs(small, rng, 8, 1 << 16)
    s_err, _ = _errors_ulp(small, sin, ALL_BILINEAR, sbm)
    s_q, _ = _errors_ulp(small, sin, ALL_BILINEAR, sbm, quantised=True)
    fields = {k: str(p.vector_format) for k in NORMAL_FIELDS}
    return {
        "unit": "bump",
        "formats": {"s": str(p.coord_format), "t": str(p.coord_format)} | fields
                   | dict.fromkeys(MATRIX_FIELDS, str(p.matrix_format))
                   | {"bump map (du, dv)": str(BUMP), "material": "unsigned 3-bit",
                      "bump_clamped": "unsigned 1-bit"},
        "inputs": int(n),
        "components_measured": int(err.size),
        "domain": (f"{p.map_width}x{p.map_height} random bump map, bilinear: every s code "
                   "of one repeat (x32 random t), every t code (x32 random s), 2^18 random; "
                   "N, A uniform in [-1, 1], one in four over the whole code range; "
                   "reference clipped to the VECTOR range"),
        "max_err_ulp": float(err.max()),
        "mean_err_ulp": float(err.mean()),
        "max_abs_err": float(err.max() * p.vector_format.ulp),
        "mean_abs_err": float(err.mean() * p.vector_format.ulp),
        "worst_input": {k: int(v[worst]) for k, v in inputs.items()},
        "weight_bits": p.weight_bits,
        "clamped_share": float(out["bump_clamped"].mean()),
        "nearest_max_err_ulp": float(near_err.max()),
        "map_16x16": {"weight_bits": small.weight_bits, "inputs": int(sin["s"].size),
                      "max_err_ulp": float(s_err.max()), "mean_err_ulp": float(s_err.mean()),
                      "max_err_ulp_at_subtexel_grid": float(s_q.max())},
        "map_bits": p.map_bits,
        "rom_bits": 0,
        "multipliers": p.multipliers,
    }
