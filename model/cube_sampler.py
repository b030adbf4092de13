"""Cube sampler: golden model, cube-map memory organisation and float64 reference.

One component serves the three cubes (``role``): the environment cube addressed by R,
the diffuse reflectance cube by N', the specular reflectance cube by R.

Contract (shared with ``hdl/cube_sampler.py``)
----------------------------------------------
Inputs per fragment: a direction of three signed ``in_width``-bit integer codes (only
ratios matter; default 18 = RAY_MANT): ``rx, ry, rz`` for the environment and specular
roles (the ReflectedRay mantissas), ``nx, ny, nz`` for the diffuse role (N', VECTOR,
sign-extended to 18 bits, or build with ``in_width=16``); ``material`` (3 bits).
Outputs: 8 bits unsigned each, ``er, eg, eb`` (environment), ``dr, dg, db`` (diffuse),
``sr, sg, sb`` (specular).

Per-frame state, one record per material index 0..7 (``model.texture_sampler``'s
layout): ``enable`` and ``bilinear`` (1) or nearest (0). A disabled material and the
zero vector (``zero`` of the cube-face selector) both give black (0, 0, 0): Env = 0 for
a material without an environment map, and a zero direction has no colour.

Cube map: six faces in OpenGL order +X, -X, +Y, -Y, +Z, -Z, each ``face_size`` S
texels square (a power of two, default 128), RGB888, stored equi-angular: texel (i, j)
of a face (column i, row j: ``faces[face, j, i]``) holds the direction whose corrected
coordinates (s', t') are the texel centre.

Datapath
--------
1. Face and face coordinates: ``model/cube_face.py`` (face by the major axis, ties
   z > y > x; s = sc/|ma|, t = tc/|ma| in S1.C, C = ``coord_frac`` = 14, FACE_COORD).
2. Arctan correction of both: ``model/arctan.py``, a' = (4/pi) atan(a), S1.C.
3. Texel coordinate x = (a' + 1)/2 S - 0.5 (centres at half-integers). In codes,
   with S = 2**m, x has F = C + 1 - m fraction bits exactly (8 at the defaults):
   ``X = A' + 2**C - 2**(F-1)``. Clamped to the face, [0, (S - 1) 2**F] (clamp to
   edge: there is no filtering across faces, so near a face edge the outermost half
   texel repeats the edge texel; a seam shows only where neighbouring faces' edge texels
   differ). Then rounded (half up, on the non-negative code) to Wb = ``weight_bits`` =
   min(``subtexel_bits``, F) fraction bits: no rounding at the defaults (F = 8 = Wb).
   i0 = X >> Wb, fx = X mod 2**Wb; i1 = i0 + 1 mod S (only with fx = 0 when i0 = S - 1,
   so the wrapped texel has weight 0).
   Nearest: i = min(floor((a' + 1)/2 S), S - 1), the texel containing the point, fx = 0.
4. Bilinear exactly as the texture sampler (the exact two-lerp sum, one rounding to
   nearest with ties away from zero): error at most 0.5 ulp of the 8-bit output
   against float64 filtering at the hardware's coordinate.

Measured (``accuracy``, face size 128, 794k directions: edges, corners, ties, texel
boundaries of every face, random of every size, uniform on the sphere; 2.38M channels):

* filter: max 0.5 ulp against float64 bilinear at the hardware's corrected coordinate;
  nearest picks exactly the float64 nearest texel of that coordinate;
* end to end against the ideal float64 chain (face coordinates, (4/pi) atan, bilinear),
  on a noise cube (neighbouring texels differ by up to 255, the worst case): max
  2.04 ulp, mean 0.29 ulp, 0.55% of channels over 1 ulp. The face coordinate (0.56 ulp
  of 2**-14) and the arctan (0.62 ulp, slope up to 4/pi) move the texel coordinate by up
  to about 1.3 * 2**-14 * S/2 = 0.005 texel per axis at S = 128, which a 255 step
  between neighbours turns into about 1.3 ulp per axis; 0.54% of nearest lookups pick
  a neighbour of the ideal texel for the same reason. On the smooth ``direction_cube``
  (neighbours differ by about 1.6) the end-to-end error is 0.51 ulp.
  (``coord_frac`` = 16 halves the coordinate error; it measured 1.46 ulp max, the rest
  being the rounding of its 10 coordinate bits to 8 weight bits.)

Memory organisation (``cube_banks``)
------------------------------------
Four banks by texel parity (bank k = px + 2 py), the six faces stacked in each bank:
address = Cat(i >> 1, j >> 1, face) = face (S/2)**2 + (j >> 1) (S/2) + (i >> 1),
2 (m - 1) + 3 bits, depth 6 (S/2)**2 (the top address bits never reach 6 or 7). Data
24 bits, red in bits 0-7, green 8-15, blue 16-23. At S = 128: 4 x 24576 x 24 bits
(2,359,296 bits) per cube.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from model.arctan import ArctanParams, arctan_lookup, arctan_model
from model.cube_face import (
    AXES,
    FACE_TABLE,
    CubeFaceParams,
    cube_face_model,
    cube_face_reference,
    cube_face_unchecked,
)
from model.cube_face import edge_inputs as cube_face_edges
from model.cube_face import random_inputs as cube_face_random
from model.formats import (
    FACE_COORD,
    RAY_MANT,
    TEXEL_CHANNEL,
    Fixed,
    check_width,
    round_half_up,
)
from model.texture_sampler import (
    ALL_BILINEAR,
    ALL_NEAREST,
    MATERIALS,
    bilinear_reference,
    bilinear_sum,
    check_material,
    check_state,
    material_map_name,
    material_state,
    parity_banks,
    power_of_two_bits,
)

__all__ = [
    "ROLES",
    "CubeSamplerParams",
    "accuracy",
    "cube_banks",
    "cube_sampler_map",
    "cube_sampler_model",
    "cube_sampler_reference",
    "cube_sampler_state",
    "direction_cube",
    "edge_inputs",
    "random_faces",
    "random_inputs",
]

#: role -> (input fields, output fields)
ROLES = {
    "environment": (("rx", "ry", "rz"), ("er", "eg", "eb")),
    "diffuse": (("nx", "ny", "nz"), ("dr", "dg", "db")),
    "specular": (("rx", "ry", "rz"), ("sr", "sg", "sb")),
}

#: The colour of a disabled material and of the zero vector.
BLACK = 0


@dataclass(frozen=True)
class CubeSamplerParams:
    """Widths, face size and role of a cube sampler (validated on construction).

    role : "environment" (default), "diffuse" or "specular": the field names.
    in_width : bits of each signed direction component, in [4, 18] (default 18).
    coord_frac : fraction bits C of the face coordinates and of the arctan ROM (S1.C),
        in [6, 16] (default 14, FACE_COORD).
    face_size : texels along a face side, a power of two in [2, 2**min(C, 12)]
        (default 128).
    subtexel_bits : most bilinear weight bits, in [1, 9] (default 8); the weights use
        Wb = min(subtexel_bits, C + 1 - log2(face_size)).
    """

    role: str = "environment"
    in_width: int = RAY_MANT.width
    coord_frac: int = FACE_COORD.frac
    face_size: int = 128
    subtexel_bits: int = 8
    cube: CubeFaceParams = field(init=False, repr=False, compare=False)
    atan: ArctanParams = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        if not isinstance(self.role, str) or self.role not in ROLES:
            raise ValueError(f"role must be one of {', '.join(ROLES)}, not {self.role!r}")
        check_width("in_width", self.in_width, lo=4, hi=18)
        check_width("coord_frac", self.coord_frac, lo=6, hi=16)
        power_of_two_bits("face_size", self.face_size, lo=1, hi=min(self.coord_frac, 12))
        check_width("subtexel_bits", self.subtexel_bits, lo=1, hi=9)
        object.__setattr__(self, "cube", CubeFaceParams(in_width=self.in_width,
                                                        coord_frac=self.coord_frac))
        object.__setattr__(self, "atan", ArctanParams(frac=self.coord_frac,
                                                        segment_bits=min(7, self.coord_frac)))

    @property
    def input_fields(self) -> tuple[str, str, str]:
        return ROLES[self.role][0]

    @property
    def output_fields(self) -> tuple[str, str, str]:
        return ROLES[self.role][1]

    @property
    def size_bits(self) -> int:  # m
        return self.face_size.bit_length() - 1

    @property
    def coord_bits(self) -> int:
        """Fraction bits F of the texel coordinate, C + 1 - m."""
        return self.coord_frac + 1 - self.size_bits

    @property
    def weight_bits(self) -> int:  # Wb
        return min(self.subtexel_bits, self.coord_bits)

    @property
    def input_format(self) -> Fixed:
        return Fixed(self.in_width, 0, True)

    @property
    def addr_bits(self) -> int:
        return 2 * (self.size_bits - 1) + 3

    @property
    def bank_depth(self) -> int:
        return 6 * (self.face_size // 2) ** 2

    @property
    def word_bits(self) -> int:
        return 3 * TEXEL_CHANNEL.width

    @property
    def map_bits(self) -> int:
        return 6 * self.face_size ** 2 * self.word_bits

    @property
    def rom_bits(self) -> int:
        return self.cube.rom_bits + 2 * self.atan.rom_bits

    @property
    def multipliers(self) -> list[str]:
        w = self.weight_bits
        cube = [f"{self.cube.recip.c1_bits}x{self.cube.recip.dx_bits} unsigned (reciprocal)"
                ] + [f"{self.cube.mag_bits}x{self.cube.recip_frac + 1} unsigned (s, t)"] * 2
        return (cube + [f"{m} (arctan)" for m in self.atan.multipliers] * 2
                + [f"9x{w} signed x unsigned (x lerp)"] * 6
                + [f"{9 + w}x{w} signed x unsigned (y lerp)"] * 3)


def cube_banks(cube_faces) -> list[list[int]]:
    """The four bank contents of a cube map (6, S, S, 3) uint8, faces stacked:
    bank k = px + 2 py, address face (S/2)**2 + (j >> 1) (S/2) + (i >> 1), word
    r | g << 8 | b << 16."""
    faces = np.asarray(cube_faces)
    if faces.ndim != 4 or faces.shape[0] != 6 or faces.shape[3] != 3 \
            or faces.shape[1] != faces.shape[2]:
        raise ValueError(f"a cube map is a (6, S, S, 3) array, not shape {faces.shape}")
    Fixed(8, 0, False).check_codes(faces, "cube map")
    f = faces.astype(np.int64)
    words = f[..., 0] | (f[..., 1] << 8) | (f[..., 2] << 16)
    per_face = [parity_banks(words[k]) for k in range(6)]
    return [[w for k in range(6) for w in per_face[k][b]] for b in range(4)]


def check_faces(p: CubeSamplerParams, cube_faces) -> np.ndarray:
    faces = np.asarray(cube_faces)
    want = (6, p.face_size, p.face_size, 3)
    if faces.shape != want:
        raise ValueError(f"cube map has shape {faces.shape}, the sampler was built for {want}")
    return Fixed(8, 0, False).check_codes(faces, "cube map").astype(np.int64)


def cube_axis(p: CubeSamplerParams, a, bilinear):
    """(i0, f) of one face axis from the corrected coordinate code a' (S1.C)."""
    C, F, W = p.coord_frac, p.coord_bits, p.weight_bits
    a = np.asarray(a, dtype=np.int64)
    x = np.minimum(np.maximum(a + ((1 << C) - (1 << (F - 1))), 0), (p.face_size - 1) << F)
    r = F - W
    if r:
        x = (x + (1 << (r - 1))) >> r
    near = np.minimum((a + (1 << C)) >> F, p.face_size - 1)
    bil = np.asarray(bilinear) == 1
    return np.where(bil, x >> W, near), np.where(bil, x & ((1 << W) - 1), 0)


def face_coordinates(p: CubeSamplerParams, inputs: dict) -> dict:
    """Stages 1-2: {"face", "zero", "s", "t"}, s and t after the arctan correction."""
    vec = {axis: p.input_format.check_codes(np.asarray(inputs[k], dtype=np.int64), k)
           for axis, k in zip(AXES, p.input_fields, strict=True)}
    cf = cube_face_model(p.cube, vec)
    return {"face": cf["face"], "zero": cf["zero"],
            "s": arctan_model(p.atan, {"a": cf["s"]})["y"],
            "t": arctan_model(p.atan, {"a": cf["t"]})["y"]}


def cube_sampler_model(p: CubeSamplerParams, inputs: dict, state: dict, cube_faces) -> dict:
    """Bit-exact colour (the role's three output fields) of each direction."""
    mat = check_material(inputs["material"])
    prep = cube_sampler_prepare(p, state, cube_faces)
    vec = [p.input_format.check_codes(np.asarray(inputs[k], dtype=np.int64), k)
           for k in p.input_fields]
    return _cube_sampler(p, vec, mat, prep)


def cube_sampler_prepare(p: CubeSamplerParams, state: dict, cube_faces) -> dict:
    """The per-frame part of the model: state and map validated, each channel of the
    map as one flat int64 array indexed by (face << 2m) | (j << m) | i."""
    enable, bilinear = check_state(state)
    faces = check_faces(p, cube_faces)
    return {"enable": enable, "bilinear": bilinear,
            "channels": [np.ascontiguousarray(faces[..., c]).reshape(-1) for c in range(3)]}


def cube_sampler_unchecked(p: CubeSamplerParams, inputs: dict, prep: dict) -> dict:
    """cube_sampler_model of int64 inputs already known to be in range, with the
    frame's :func:`cube_sampler_prepare`. The directions are only looked at where the
    material enables the map (the others are BLACK whatever they are)."""
    mat = inputs["material"]
    on = prep["enable"][mat] == 1
    count = int(np.count_nonzero(on))
    if count == on.size:
        return _cube_sampler(p, [inputs[k] for k in p.input_fields], mat, prep)
    out = {name: np.full(on.shape, BLACK, dtype=np.int64) for name in p.output_fields}
    if count:
        sel = np.flatnonzero(on)
        sub = _cube_sampler(p, [inputs[k][sel] for k in p.input_fields], mat[sel], prep)
        for name in p.output_fields:
            out[name][sel] = sub[name]
    return out


def _cube_sampler(p: CubeSamplerParams, vec: list, mat, prep: dict) -> dict:
    enable, bilinear = prep["enable"], prep["bilinear"]
    cf = cube_face_unchecked(p.cube, vec)
    # the arctan ROM of every coordinate code, tabulated once (arctan_lookup)
    atan, lo = arctan_lookup(p.atan), p.atan.input_format.min_code
    fc = {"face": cf["face"], "zero": cf["zero"],
          "s": atan.take(cf["s"] - lo), "t": atan.take(cf["t"] - lo)}
    bil = bilinear[mat]
    i0, fx = cube_axis(p, fc["s"], bil)
    j0, fy = cube_axis(p, fc["t"], bil)
    m = p.size_bits
    i1 = (i0 + 1) & (p.face_size - 1)
    j1 = (j0 + 1) & (p.face_size - 1)
    # flat texel addresses (face, j, i) of the four corners
    row0 = (fc["face"] << (2 * m)) | (j0 << m)
    row1 = (fc["face"] << (2 * m)) | (j1 << m)
    corners = (row0 | i0, row0 | i1, row1 | i0, row1 | i1)
    show = (enable[mat] == 1) & (fc["zero"] == 0)
    w = p.weight_bits
    out = {}
    for name, ch in zip(p.output_fields, prep["channels"], strict=True):
        s = bilinear_sum(*(ch.take(a) for a in corners), fx, fy, w)
        # s >= 0 (weights and texels are): round_shift is half-up
        out[name] = np.where(show, round_half_up(s, 2 * w), BLACK)
    return out


def cube_sampler_reference(p: CubeSamplerParams, inputs: dict, state: dict, cube_faces, *,
                           coordinates: str = "exact") -> dict:
    """Float64 colour in 8-bit units. ``coordinates``: "exact" (float face coordinates
    and (4/pi) atan of the direction), "atan" (from the model's corrected codes a', exact
    after that), "grid" (the model's sub-texel grid position: the filter alone)."""
    mat = check_material(inputs["material"])
    enable, bilinear = check_state(state)
    faces = check_faces(p, cube_faces)
    S = p.face_size
    if coordinates == "exact":
        vec = {axis: np.asarray(inputs[k], dtype=np.int64)
               for axis, k in zip(AXES, p.input_fields, strict=True)}
        ref = cube_face_reference(p.cube, vec)
        face = ref["face"]
        sa, ta = (4.0 / np.pi * np.arctan(ref[k]) for k in ("s", "t"))
        zero = (vec["vx"] == 0) & (vec["vy"] == 0) & (vec["vz"] == 0)
        x, y = (sa + 1) / 2 * S - 0.5, (ta + 1) / 2 * S - 0.5
    elif coordinates in ("atan", "grid"):
        fc = face_coordinates(p, inputs)
        face, zero = fc["face"], fc["zero"] == 1
        if coordinates == "atan":
            sa, ta = (fc[k] * 2.0 ** -p.coord_frac for k in ("s", "t"))
            x, y = (sa + 1) / 2 * S - 0.5, (ta + 1) / 2 * S - 0.5
        else:
            i0, fx = cube_axis(p, fc["s"], ALL_BILINEAR["bilinear"][mat])
            j0, fy = cube_axis(p, fc["t"], ALL_BILINEAR["bilinear"][mat])
            x, y = i0 + fx / float(1 << p.weight_bits), j0 + fy / float(1 << p.weight_bits)
            sa, ta = (fc[k] * 2.0 ** -p.coord_frac for k in ("s", "t"))
    else:
        raise ValueError(f"coordinates must be 'exact', 'atan' or 'grid', not {coordinates!r}")
    x, y = np.clip(x, 0, S - 1), np.clip(y, 0, S - 1)
    # bilinear_reference works on one image: gather each fragment's face
    out = {name: np.zeros(x.shape) for name in p.output_fields}
    near_i = np.minimum(np.floor((sa + 1) / 2 * S), S - 1).astype(np.int64)
    near_j = np.minimum(np.floor((ta + 1) / 2 * S), S - 1).astype(np.int64)
    for k in range(6):
        sel = face == k
        if not np.any(sel):
            continue
        bil = bilinear_reference(faces[k], x[sel], y[sel], wrap=False)
        near = faces[k][near_j[sel], near_i[sel]]
        b = bilinear[mat][sel] == 1
        for c, name in enumerate(p.output_fields):
            out[name][sel] = np.where(b, bil[:, c], near[:, c])
    show = (enable[mat] == 1) & ~zero
    return {name: np.where(show, v, float(BLACK)) for name, v in out.items()}


def cube_sampler_state(scene, role: str = "environment", materials=None) -> dict:
    """Per-material state from a Scene: environment: enable = the material has an
    environment map; diffuse and specular: enable = the scene's lighting is
    "reflectance" (VISA's cubes). bilinear = the material's filter."""
    if role not in ROLES:
        raise ValueError(f"role must be one of {', '.join(ROLES)}, not {role!r}")
    if role == "environment":
        return material_state(scene, "environment", materials)
    return material_state(scene, None, materials, enabled=scene.lighting == "reflectance")


def cube_sampler_map(scene, materials=None):
    """The one environment cube (6, S, S, 3) the materials use, or None. (The diffuse and
    specular cubes are computed by the host for the scene's lights.)"""
    name = material_map_name(scene, "environment", materials)
    return None if name is None else np.asarray(scene.cube_maps[name].faces)


def random_faces(rng: np.random.Generator, size: int) -> np.ndarray:
    """Six noise faces, each with a 0/255 alternating first row and column (extremes at
    the face edges)."""
    f = rng.integers(0, 256, (6, size, size, 3), dtype=np.int64)
    f[:, 0, ::2] = 0
    f[:, 0, 1::2] = 255
    f[:, ::2, -1] = 255
    f[:, 1::2, -1] = 0
    return f.astype(np.uint8)


def texel_directions(size: int) -> np.ndarray:
    """(6, S, S, 3) unit directions of the texel centres of an equi-angular cube: texel
    (i, j) of a face is at corrected coordinates s' = (2 i + 1)/S - 1, t' = (2 j + 1)/S - 1,
    i.e. face coordinates tan(s' pi/4), tan(t' pi/4), placed by the OpenGL face table."""
    c = np.tan(((2 * np.arange(size) + 1) / size - 1) * np.pi / 4)
    a = np.broadcast_to(c[None, :], (size, size))   # s: along the column index i
    b = np.broadcast_to(c[:, None], (size, size))   # t: along the row index j
    out = np.zeros((6, size, size, 3))
    for face, (major, s_axis, s_neg, t_axis, t_neg) in enumerate(FACE_TABLE):
        out[face, :, :, major] = -1.0 if face & 1 else 1.0
        out[face, :, :, s_axis] = -a if s_neg else a
        out[face, :, :, t_axis] = -b if t_neg else b
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def direction_cube(size: int) -> np.ndarray:
    """A smooth test cube whose texels show their own direction: colour
    round(127.5 (1 + d)) of the texel centre's unit direction d (x red, y green, z blue).
    Sampling it at a direction v gives about 127.5 (1 + v/|v|): a check of the face
    table, the orientation and the equi-angular addressing end to end."""
    return np.floor(127.5 * (1.0 + texel_directions(size)) + 0.5).astype(np.uint8)


def _named(p: CubeSamplerParams, vec: dict, material) -> dict:
    out = {k: vec[a] for a, k in zip(AXES, p.input_fields, strict=True)}
    out["material"] = np.asarray(material, dtype=np.int64)
    return out


def random_inputs(p: CubeSamplerParams, rng: np.random.Generator, n: int) -> dict:
    """The cube-face selector's random directions (every size, one in eight with a tie),
    random materials."""
    return _named(p, cube_face_random(p.cube, rng, n), rng.integers(0, MATERIALS, n))


def edge_inputs(p: CubeSamplerParams) -> dict:
    """The cube-face selector's edge vectors (every triple of 0, +-1, +-2, the range ends
    and the middle: the zero vector, each axis alone, face edges and corners, ties of two
    and three components with every sign), plus directions at the texel boundaries of
    every face: for each face its edges, corners and centre, and the corrected
    coordinate at every texel centre and edge along the middle row; materials cycle."""
    base = cube_face_edges(p.cube)
    top = (1 << (p.in_width - 1)) - 1
    # along +Z: (x, 0, top) for x hitting a' at texel centres and edges of row S/2
    S = p.face_size
    k = np.arange(2 * S + 1)
    a_prime = k / (2.0 * S) * 2 - 1                       # texel edges and centres
    x = np.round(np.tan(a_prime * np.pi / 4) * top).astype(np.int64)
    line = {"vx": x, "vy": np.zeros_like(x), "vz": np.full_like(x, top)}
    # every face, directions along all axes with this line's coordinates on both minors
    sweeps = [line]
    for major in range(3):
        for sign in (1, -1):
            for minor in range(3):
                if minor == major:
                    continue
                v = [np.zeros_like(x)] * 3
                v[major] = np.full_like(x, sign * top)
                v[minor] = x
                v[3 - major - minor] = x[::-1].copy()
                sweeps.append(dict(zip(AXES, v, strict=True)))
    vec = {a: np.concatenate([base[a]] + [s[a] for s in sweeps]) for a in AXES}
    n = vec["vx"].size
    return _named(p, vec, np.arange(n) % MATERIALS)


def _errors(p, inputs, faces, state, coordinates):
    out = cube_sampler_model(p, inputs, state, faces)
    ref = cube_sampler_reference(p, inputs, state, faces, coordinates=coordinates)
    return np.concatenate([np.abs(out[k] - ref[k]) for k in p.output_fields])


def _measurement_inputs(p: CubeSamplerParams, rng: np.random.Generator, n: int) -> dict:
    """Edges, ``n`` random directions, and n/2 directions uniform on the sphere."""
    e, r = edge_inputs(p), random_inputs(p, rng, n)
    g = rng.normal(size=(3, n // 2))
    g *= ((1 << (p.in_width - 1)) - 1) / np.abs(g).max(axis=0)
    sph = _named(p, dict(zip(AXES, np.round(g).astype(np.int64), strict=True)),
                 np.zeros(n // 2))
    out = {k: np.concatenate([e[k], r[k], sph[k]]) for k in e}
    out["material"] = np.zeros(out["material"].size, dtype=np.int64)
    return out


def accuracy(p: CubeSamplerParams | None = None, *, seed: int = 2024,
             n_random: int = 1 << 19) -> dict:
    """Bilinear error in 8-bit ulps against float64 on a noise cube (the worst case:
    neighbouring texels differ by up to 255): end to end ("exact": the float64 face
    coordinates and atan of the direction), from the hardware's corrected coordinate
    ("atan"), and of the filter alone ("grid"); also at face size 16, for nearest, and
    end to end on the smooth ``direction_cube`` (neighbours differ by about 1.6)."""
    p = p or CubeSamplerParams()
    rng = np.random.default_rng(seed)
    faces = random_faces(rng, p.face_size)
    inputs = _measurement_inputs(p, rng, n_random)
    n = inputs["material"].size
    err = _errors(p, inputs, faces, ALL_BILINEAR, "exact")
    worst = int(np.argmax(err)) % n
    err_atan = _errors(p, inputs, faces, ALL_BILINEAR, "atan")
    err_grid = _errors(p, inputs, faces, ALL_BILINEAR, "grid")
    near = _errors(p, inputs, faces, ALL_NEAREST, "exact")
    near_atan = _errors(p, inputs, faces, ALL_NEAREST, "atan")
    small = CubeSamplerParams(role=p.role, in_width=p.in_width, coord_frac=p.coord_frac,
                              face_size=16, subtexel_bits=p.subtexel_bits)
    sfaces = random_faces(rng, 16)
    sin = _measurement_inputs(small, rng, n_random // 4)
    s_exact = _errors(small, sin, sfaces, ALL_BILINEAR, "exact")
    s_grid = _errors(small, sin, sfaces, ALL_BILINEAR, "grid")
    smooth = _errors(p, inputs, direction_cube(p.face_size), ALL_BILINEAR, "exact")
    names = p.output_fields
    return {
        "unit": "cube_sampler",
        "formats": {k: str(p.input_format) for k in p.input_fields}
                   | {"material": "unsigned 3-bit", "face coordinates": str(p.cube.coord_format)}
                   | dict.fromkeys(names, str(TEXEL_CHANNEL)),
        "inputs": int(n),
        "channels_measured": int(err.size),
        "domain": (f"face size {p.face_size}, noise cube map, bilinear: "
                   f"{edge_inputs(p)['material'].size} edge directions (face edges, corners, "
                   f"ties, texel boundaries), {n_random} random directions of every size, "
                   f"{n_random // 2} uniform on the sphere; error against float64 face "
                   "coordinates, atan and bilinear filtering of the same texels"),
        "max_err_ulp": float(err.max()),
        "mean_err_ulp": float(err.mean()),
        "max_abs_err": float(err.max() / 255.0),
        "mean_abs_err": float(err.mean() / 255.0),
        "worst_input": {k: int(v[worst]) for k, v in inputs.items()},
        "share_over_1_ulp": float(np.mean(err > 1.0)),
        "weight_bits": p.weight_bits,
        "from_hardware_atan_max_err_ulp": float(err_atan.max()),
        "filter_only_max_err_ulp": float(err_grid.max()),
        "direction_cube_max_err_ulp": float(smooth.max()),
        "direction_cube_mean_err_ulp": float(smooth.mean()),
        "nearest_max_err_ulp": float(near.max()),
        "nearest_mismatch_share": float(np.mean(near > 0)),
        "nearest_from_hardware_atan_max_err_ulp": float(near_atan.max()),
        "face_16": {"weight_bits": small.weight_bits, "inputs": int(sin["material"].size),
                    "max_err_ulp": float(s_exact.max()), "mean_err_ulp": float(s_exact.mean()),
                    "filter_only_max_err_ulp": float(s_grid.max())},
        "map_bits": p.map_bits,
        "rom_bits": p.rom_bits,
        "multipliers": p.multipliers,
    }
