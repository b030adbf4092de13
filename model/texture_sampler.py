"""Texture sampler: golden model, map memory organisation and float64 reference.

This module also holds what the three map readers share (``model/bump.py``,
``model/cube_sampler.py`` import it): the per-material state, the parity-bank memory
organisation, the wrap addressing and the exact bilinear sum.

Contract (shared with ``hdl/texture_sampler.py``)
-------------------------------------------------
Inputs per fragment: ``u``, ``v`` in TEXCOORD (S4.13 at the defaults: ``coord_width``
bits signed, C = ``coord_frac`` fraction bits), in map repeats (the map wraps at every
integer); ``material`` (3 bits unsigned), the fragment's material index.
Output: ``tr``, ``tg``, ``tb``, 8 bits unsigned each (TEXEL_CHANNEL, 255 = 1.0).

Per-frame state (a register table, one record per material index 0..7):
``enable`` (the material has a texture) and ``bilinear`` (1 bilinear, 0 nearest).
A fragment of a material without a texture gets (255, 255, 255): T = (1, 1, 1).

Map: an RGB888 image of ``map_width`` x ``map_height`` texels (powers of two, default
256 x 256). Texel (i, j) is column i (from u) and row j (from v) of the image array
``image[j, i]``: row 0 is v = 0 (OpenGL's convention: the first row of data is t = 0).

Addressing (wrap, texel centres at half-integers)
-------------------------------------------------
With ``W = 2**nx`` texels across, the texel coordinate is x = u * W - 0.5: texel i
covers x in [i - 0.5, i + 0.5) and its centre is x = i.

* In codes: u has C fraction bits, so x has Fx = C - nx fraction bits exactly:
  ``X = U - 2**(Fx - 1)`` (the -0.5 is exact because Fx >= 1 is enforced). Wrapping is
  ``X mod 2**C`` (the C low bits: nx texel bits over Fx fraction bits), so every input
  code is legal and the integer bits of u only select the repeat.
* Nearest: the texel containing u * W: i = floor(u * W) mod W = the bits [Fx, C) of U.
  A coordinate exactly on a texel edge picks the texel to its right (floor).
* Bilinear: the sub-texel weight keeps ``weight_bits`` = Wb = min(``subtexel_bits``,
  C - max(nx, ny)) fraction bits (one count for both axes). Where an axis has more
  (Fx > Wb, small maps), X is rounded to Wb bits first: to nearest, half up, on the
  wrapped (non-negative) code, which is ties away from zero and keeps wrap periodic;
  a carry out of the top wraps to texel 0. Then i0 = X >> Wb, fx = X mod 2**Wb,
  i1 = (i0 + 1) mod W; the same for y.
  At the defaults (C = 13, 256 texels) only 13 - 8 = 5 fraction bits exist: the
  weights are exact, and the 8 sub-texel bits Direct3D 11 asks for would need a
  TEXCOORD with 16 fraction bits at 256 texels (for wrapped maps only frac(u) matters,
  so an unsigned UQ0.18 coordinate, wrapped before this unit, would give 10).

Filtering (one rounding)
------------------------
Per channel, with texels t00 = (i0, j0), t10 = (i1, j0), t01 = (i0, j1), t11 = (i1, j1):

    a0 = t00 * 2**Wb + (t10 - t00) * fx,   a1 = t01 * 2**Wb + (t11 - t01) * fx
    S  = a0 * 2**Wb + (a1 - a0) * fy        (= sum t_ij wx_i wy_j, exact, 2 Wb fraction bits)
    result = round(S / 2**(2 Wb))            (to nearest, ties away from zero; S >= 0)

S is exact, so the result is the correctly rounded bilinear value of the (possibly
sub-texel-rounded) coordinate: error at most 0.5 ulp of the 8-bit output against
float64 bilinear filtering of the same texels at the same coordinate; at the defaults
(weights exact) that is also the error against the ideal coordinate u * W - 0.5.
A convex combination of 8-bit texels stays in [0, 255]: no saturation. Nearest is the
same datapath with i0 the nearest texel and fx = fy = 0 (S = t00 * 2**(2 Wb)).

Measured (``accuracy``, noise map with 0/255 rows, every u and every v code of one
repeat plus random fragments, 2.36M channels): at 256 x 256 max 0.5 ulp (the ties),
mean 0.25 ulp; nearest equals the float64 nearest texel everywhere. At 16 x 16
(8 weight bits, the coordinate's 9 rounded to 8): 0.5 ulp at the sub-texel grid,
max 1.38 ulp (mean 0.29) against the exact coordinate, which is the sub-texel
rounding (up to 2**-9 texel per axis times a neighbour difference of 255).

Memory organisation (``texture_banks``)
---------------------------------------
Four banks by texel parity, bank k = px + 2 py holding the texels with i mod 2 = px,
j mod 2 = py, so that any 2x2 footprint (i0, i0+1) x (j0, j0+1), wrapped, has exactly
one texel in each bank and is read in one clock. Bank address (nx - 1 + ny - 1 bits)
= (j >> 1) * (W / 2) + (i >> 1), i.e. ``Cat(i >> 1, j >> 1)``; depth W H / 4. Data:
24 bits, red in bits 0-7, green 8-15, blue 16-23. For the footprint the odd-parity
bank reads column i0 >> 1 and the even one ((i0 + 1) >> 1) mod (W / 2) (the same
i0 >> 1 when i0 is even), likewise for rows; the one-clock-late parities of (i0, j0)
then say which bank holds which corner. 256 x 256: 4 x 16384 x 24 bits (1.5 Mbit).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from model.formats import TEXCOORD, TEXEL_CHANNEL, Fixed, check_width, round_half_up

__all__ = [
    "ALL_BILINEAR",
    "ALL_NEAREST",
    "MATERIALS",
    "STATE_FIELDS",
    "TextureSamplerParams",
    "accuracy",
    "bilinear_reference",
    "bilinear_sum",
    "check_material",
    "check_state",
    "edge_coordinates",
    "edge_inputs",
    "footprint",
    "material_map_name",
    "material_state",
    "parity_banks",
    "power_of_two_bits",
    "random_image",
    "random_inputs",
    "texture_banks",
    "texture_sampler_map",
    "texture_sampler_model",
    "texture_sampler_reference",
    "texture_sampler_state",
    "wrap_footprint",
    "wrap_nearest",
]

#: Material indices (the fragment's 3-bit ``material`` field): rows of the state table.
MATERIALS = 8
#: Fields of one material's sampler state (each 1 bit).
STATE_FIELDS = ("enable", "bilinear")
#: Output fields, red, green, blue.
OUTPUTS = ("tr", "tg", "tb")
#: The output of a material without a texture (T = 1).
NO_TEXTURE = 255


def power_of_two_bits(name: str, value, *, lo: int, hi: int) -> int:
    """log2 of a power-of-two size parameter in [2**lo, 2**hi], with a clear message."""
    if not isinstance(value, int) or isinstance(value, bool):
        raise TypeError(f"{name} must be an int, not {type(value).__name__} {value!r}")
    if value < 1 or value & (value - 1):
        raise ValueError(f"{name} must be a power of two, not {value}")
    bits = value.bit_length() - 1
    if not lo <= bits <= hi:
        raise ValueError(f"{name} must be in [{1 << lo}, {1 << hi}], not {value}")
    return bits


@dataclass(frozen=True)
class TextureSamplerParams:
    """Widths and map size of the texture sampler (all validated on construction).

    coord_width : bits of u and v (signed), in [2, 24]; default 18 (TEXCOORD).
    coord_frac : fraction bits C of u and v, in [2, coord_width - 1]; default 13.
    map_width, map_height : texels across and down, powers of two in
        [2, 2**(C - 1)] (so that the texel coordinate has a fraction bit for the -0.5).
    subtexel_bits : most fraction bits of the bilinear weights, in [1, 9] (9 keeps the
        second lerp's operand at 18 bits); default 8 (Direct3D 11). The weights use
        ``weight_bits`` = min(subtexel_bits, C - log2(max(map_width, map_height))).
    """

    coord_width: int = TEXCOORD.width
    coord_frac: int = TEXCOORD.frac
    map_width: int = 256
    map_height: int = 256
    subtexel_bits: int = 8

    def __post_init__(self):
        check_width("coord_width", self.coord_width, lo=2, hi=24)
        check_width("coord_frac", self.coord_frac, lo=2, hi=self.coord_width - 1)
        power_of_two_bits("map_width", self.map_width, lo=1, hi=self.coord_frac - 1)
        power_of_two_bits("map_height", self.map_height, lo=1, hi=self.coord_frac - 1)
        check_width("subtexel_bits", self.subtexel_bits, lo=1, hi=9)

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
    def addr_bits(self) -> int:
        return self.nx + self.ny - 2

    @property
    def bank_depth(self) -> int:
        return self.map_width * self.map_height // 4

    @property
    def word_bits(self) -> int:
        return 3 * TEXEL_CHANNEL.width

    @property
    def map_bits(self) -> int:
        return self.map_width * self.map_height * self.word_bits

    @property
    def multipliers(self) -> list[str]:
        w = self.weight_bits
        return ([f"9x{w} signed x unsigned (x lerp)"] * 6
                + [f"{9 + w}x{w} signed x unsigned (y lerp)"] * 3)


# ---------------------------------------------------------------------------------------
# Shared by the three map readers


def check_state(state: dict, what: str = "state") -> tuple[np.ndarray, np.ndarray]:
    """(enable, bilinear): MATERIALS 0/1 codes each, validated."""
    out = []
    for name in STATE_FIELDS:
        if name not in state:
            raise ValueError(f"{what} has no field {name!r} (fields: {', '.join(STATE_FIELDS)})")
        codes = np.asarray(state[name], dtype=np.int64).reshape(-1)
        if codes.size != MATERIALS:
            raise ValueError(f"{what} {name} needs {MATERIALS} entries (one per material), "
                             f"not {codes.size}")
        out.append(Fixed(1, 0, False).check_codes(codes, f"{what} {name}"))
    return out[0], out[1]


def check_material(material) -> np.ndarray:
    return Fixed(3, 0, False).check_codes(np.asarray(material, dtype=np.int64), "material")


def wrap_nearest(code, frac: int, size_bits: int) -> np.ndarray:
    """Texel index floor(code * 2**(n - C)) mod 2**n: the texel containing the point."""
    return (np.asarray(code, dtype=np.int64) >> (frac - size_bits)) & ((1 << size_bits) - 1)


def wrap_footprint(code, frac: int, size_bits: int, weight_bits: int):
    """(i0, f) of the bilinear footprint: texel coordinate x = code * 2**(n - C) - 0.5,
    wrapped mod 2**n, rounded (half up) to ``weight_bits`` fraction bits."""
    fbits = frac - size_bits
    x = (np.asarray(code, dtype=np.int64) - (1 << (fbits - 1))) & ((1 << frac) - 1)
    r = fbits - weight_bits
    if r:
        x = ((x + (1 << (r - 1))) >> r) & ((1 << (size_bits + weight_bits)) - 1)
    return x >> weight_bits, x & ((1 << weight_bits) - 1)


def bilinear_sum(t00, t10, t01, t11, fx, fy, weight_bits: int) -> np.ndarray:
    """Exact sum_ij t_ij wx_i wy_j at 2 Wb fraction bits, in the hardware's order."""
    w = weight_bits
    a0 = (t00 << w) + (t10 - t00) * fx
    a1 = (t01 << w) + (t11 - t01) * fx
    return (a0 << w) + (a1 - a0) * fy


def parity_banks(words: np.ndarray) -> list[list[int]]:
    """Bank k = px + 2 py of an (H, W) array of texel words: the texels of x parity px,
    y parity py, at address (j >> 1) * (W / 2) + (i >> 1)."""
    words = np.asarray(words)
    h, w = words.shape
    for name, n in (("height", h), ("width", w)):
        if n < 2 or n & (n - 1):
            raise ValueError(f"map {name} must be a power of two >= 2, not {n}")
    return [[int(x) for x in words[py::2, px::2].reshape(-1)]
            for py in (0, 1) for px in (0, 1)]


def bilinear_reference(values: np.ndarray, x, y, *, wrap: bool) -> np.ndarray:
    """Float64 bilinear filtering of ``values`` (H, W, ...) at texel coordinates (x, y)
    (texel (i, j) = values[j, i], centre at (i, j)); ``wrap`` or clamp to the edge."""
    h, w = values.shape[:2]
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = x - x0, y - y0
    x0, y0 = x0.astype(np.int64), y0.astype(np.int64)

    def index(k, n):
        return np.mod(k, n) if wrap else np.clip(k, 0, n - 1)

    i0, i1, j0, j1 = index(x0, w), index(x0 + 1, w), index(y0, h), index(y0 + 1, h)
    v = values.astype(np.float64)
    shape = (-1,) + (1,) * (values.ndim - 2)
    fx, fy = fx.reshape(shape), fy.reshape(shape)
    return ((v[j0, i0] * (1 - fx) + v[j0, i1] * fx) * (1 - fy)
            + (v[j1, i0] * (1 - fx) + v[j1, i1] * fx) * fy)


def material_state(scene, attr: str | None, materials=None, *, enabled=None) -> dict:
    """State table of the materials (index k = ``materials[k]``, default the scene's
    order): ``enable`` = the material names a map in ``attr`` (or ``enabled``, if given),
    ``bilinear`` = its filter. Unused rows are 0."""
    names = list(scene.materials) if materials is None else list(materials)
    if len(names) > MATERIALS:
        raise ValueError(f"{len(names)} materials, the hardware has {MATERIALS} indices")
    enable = np.zeros(MATERIALS, dtype=np.int64)
    bilinear = np.zeros(MATERIALS, dtype=np.int64)
    for k, name in enumerate(names):
        mat = scene.materials[name]
        if mat.filter not in ("nearest", "bilinear"):
            raise ValueError(f"material {name!r}: filter must be 'nearest' or 'bilinear', "
                             f"not {mat.filter!r}")
        on = (getattr(mat, attr) is not None) if enabled is None else bool(enabled)
        enable[k] = int(on)
        bilinear[k] = int(mat.filter == "bilinear")
    return {"enable": enable, "bilinear": bilinear}


def material_map_name(scene, attr: str, materials=None) -> str | None:
    """The one map name the materials use in ``attr`` (one memory per map kind)."""
    names = list(scene.materials) if materials is None else list(materials)
    used = sorted({getattr(scene.materials[n], attr) for n in names} - {None})
    if len(used) > 1:
        raise ValueError(f"the materials use {len(used)} different {attr} maps "
                         f"({', '.join(used)}); the hardware holds one per frame")
    return used[0] if used else None


# ---------------------------------------------------------------------------------------
# Texture sampler


def texture_banks(image) -> list[list[int]]:
    """The four bank contents of an RGB888 image (H, W, 3): r | g << 8 | b << 16."""
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"a texture is an (H, W, 3) array, not shape {img.shape}")
    Fixed(8, 0, False).check_codes(img, "texture")
    img = img.astype(np.int64)
    return parity_banks(img[..., 0] | (img[..., 1] << 8) | (img[..., 2] << 16))


def check_image(p: TextureSamplerParams, image) -> np.ndarray:
    img = np.asarray(image)
    want = (p.map_height, p.map_width, 3)
    if img.shape != want:
        raise ValueError(f"texture has shape {img.shape}, the sampler was built for {want}")
    return Fixed(8, 0, False).check_codes(img, "texture").astype(np.int64)


def footprint(p, u, v, bilinear):
    """(i0, j0, fx, fy): nearest texel with zero weights, or the bilinear footprint.

    ``p`` is any params object with ``coord_frac``, ``nx``, ``ny`` and ``weight_bits``
    (the texture sampler's and the bump engine's)."""
    iu, fu = wrap_footprint(u, p.coord_frac, p.nx, p.weight_bits)
    jv, fv = wrap_footprint(v, p.coord_frac, p.ny, p.weight_bits)
    bil = bilinear == 1
    i0 = np.where(bil, iu, wrap_nearest(u, p.coord_frac, p.nx))
    j0 = np.where(bil, jv, wrap_nearest(v, p.coord_frac, p.ny))
    return i0, j0, np.where(bil, fu, 0), np.where(bil, fv, 0)


def texture_sampler_model(p: TextureSamplerParams, inputs: dict, state: dict,
                          image) -> dict:
    """Bit-exact {"tr", "tg", "tb"} for inputs {"u", "v", "material"}."""
    u = p.coord_format.check_codes(np.asarray(inputs["u"], dtype=np.int64), "u")
    v = p.coord_format.check_codes(np.asarray(inputs["v"], dtype=np.int64), "v")
    mat = check_material(inputs["material"])
    prep = texture_sampler_prepare(p, state, image)
    return _texture_sampler(p, u, v, mat, prep)


def texture_sampler_prepare(p: TextureSamplerParams, state: dict, image) -> dict:
    """The per-frame part of the model: state and image validated, each channel of the
    image as one flat int64 array indexed by (j << nx) | i."""
    enable, bilinear = check_state(state)
    img = check_image(p, image)
    return {"enable": enable, "bilinear": bilinear,
            "channels": [np.ascontiguousarray(img[..., c]).reshape(-1) for c in range(3)]}


def texture_sampler_unchecked(p: TextureSamplerParams, inputs: dict, prep: dict) -> dict:
    """texture_sampler_model of int64 inputs already known to be in range, with the
    frame's :func:`texture_sampler_prepare`; (u, v) are only looked at where the
    material enables the texture (the others are NO_TEXTURE whatever they are)."""
    mat = inputs["material"]
    on = prep["enable"][mat] == 1
    count = int(np.count_nonzero(on))
    if count == on.size:
        return _texture_sampler(p, inputs["u"], inputs["v"], mat, prep)
    out = {name: np.full(on.shape, NO_TEXTURE, dtype=np.int64) for name in OUTPUTS}
    if count:
        sel = np.flatnonzero(on)
        sub = _texture_sampler(p, inputs["u"][sel], inputs["v"][sel], mat[sel], prep)
        for name in OUTPUTS:
            out[name][sel] = sub[name]
    return out


def _texture_sampler(p: TextureSamplerParams, u, v, mat, prep: dict) -> dict:
    enable, bilinear = prep["enable"], prep["bilinear"]
    i0, j0, fx, fy = footprint(p, u, v, bilinear[mat])
    i1 = (i0 + 1) & (p.map_width - 1)
    j1 = (j0 + 1) & (p.map_height - 1)
    # flat texel addresses (j, i) of the four corners
    row0, row1 = j0 << p.nx, j1 << p.nx
    corners = (row0 | i0, row0 | i1, row1 | i0, row1 | i1)
    w = p.weight_bits
    show = enable[mat] == 1
    out = {}
    for name, ch in zip(OUTPUTS, prep["channels"], strict=True):
        s = bilinear_sum(*(ch.take(a) for a in corners), fx, fy, w)
        # s >= 0 (weights and texels are): round_shift is half-up
        out[name] = np.where(show, round_half_up(s, 2 * w), NO_TEXTURE)
    return out


def texture_sampler_reference(p: TextureSamplerParams, inputs: dict, state: dict, image,
                              *, quantised: bool = False) -> dict:
    """Float64 result in 8-bit units: bilinear at x = u W - 0.5 (``quantised``: at the
    coordinate rounded to ``weight_bits``, the sub-texel grid), nearest texel, or 255."""
    u = np.asarray(inputs["u"], dtype=np.int64)
    v = np.asarray(inputs["v"], dtype=np.int64)
    mat = check_material(inputs["material"])
    enable, bilinear = check_state(state)
    img = check_image(p, image)
    if quantised:
        i0, fu = wrap_footprint(u, p.coord_frac, p.nx, p.weight_bits)
        j0, fv = wrap_footprint(v, p.coord_frac, p.ny, p.weight_bits)
        x = i0 + fu / float(1 << p.weight_bits)
        y = j0 + fv / float(1 << p.weight_bits)
    else:
        x = p.coord_format.to_float(u) * p.map_width - 0.5
        y = p.coord_format.to_float(v) * p.map_height - 0.5
    bil = bilinear_reference(img, x, y, wrap=True)
    near = img[wrap_nearest(v, p.coord_frac, p.ny), wrap_nearest(u, p.coord_frac, p.nx)]
    out = {}
    for c, name in enumerate(OUTPUTS):
        val = np.where(bilinear[mat] == 1, bil[:, c], near[:, c])
        out[name] = np.where(enable[mat] == 1, val, float(NO_TEXTURE))
    return out


def texture_sampler_state(scene, materials=None) -> dict:
    """Per-material state from a Scene: enable = has a texture, bilinear = its filter."""
    return material_state(scene, "texture", materials)


def texture_sampler_map(scene, materials=None):
    """The one texture image (H, W, 3) the materials use, or None."""
    name = material_map_name(scene, "texture", materials)
    return None if name is None else np.asarray(scene.textures[name])


def edge_coordinates(frac: int, width: int, size_bits: int, weight_bits: int) -> list[int]:
    """Coordinate codes at the places that matter for a map of 2**size_bits texels:
    0 and +-1 code, texel centres and edges at both ends, the wrap boundaries (0, 1, -1,
    the ends of the range), and the ties of the sub-texel rounding."""
    fbits = frac - size_bits
    lo, hi = -(1 << (width - 1)), (1 << (width - 1)) - 1
    one, last = 1 << frac, ((1 << size_bits) - 1) << fbits
    half = 1 << (fbits - 1)
    vals = {0, 1, -1, half, half - 1, half + 1, -half, -half - 1, 1 << fbits,
            (1 << fbits) - 1, last, last + half, last + half - 1, one - 1, one, one + 1,
            -one, -one + half, lo, lo + 1, hi, hi - 1, 3 * half}
    r = fbits - weight_bits
    if r:
        tie = 1 << (r - 1)  # the rounding of x = U - half to weight_bits: ties
        vals |= {half + tie, half - tie, half + 3 * tie, half + tie - 1, half - 1 - tie}
    return sorted(v for v in vals if lo <= v <= hi)


def edge_inputs(p: TextureSamplerParams) -> dict:
    """Every pair of ``edge_coordinates`` of u and v, cycling through the materials."""
    cu = np.array(edge_coordinates(p.coord_frac, p.coord_width, p.nx, p.weight_bits))
    cv = np.array(edge_coordinates(p.coord_frac, p.coord_width, p.ny, p.weight_bits))
    u, v = (g.reshape(-1) for g in np.meshgrid(cu, cv, indexing="ij"))
    return {"u": u, "v": v, "material": np.arange(u.size, dtype=np.int64) % MATERIALS}


def random_inputs(p: TextureSamplerParams, rng: np.random.Generator, n: int) -> dict:
    """Half uniform over the whole code range, half over [-2, 2) (a few repeats);
    random materials."""
    fmt = p.coord_format
    near = min(2 << p.coord_frac, fmt.max_code)

    def coord():
        wide = rng.integers(fmt.min_code, fmt.max_code + 1, n)
        small = rng.integers(-near, near, n)
        return np.where(rng.random(n) < 0.5, wide, small)

    return {"u": coord(), "v": coord(), "material": rng.integers(0, MATERIALS, n)}


def random_image(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    """A test image: uniform noise, with one row and one column of 0/255 extremes."""
    img = rng.integers(0, 256, (height, width, 3), dtype=np.int64)
    img[0, ::2] = 0
    img[0, 1::2] = 255
    img[::2, 0] = 255
    img[1::2, 0] = 0
    return img.astype(np.uint8)


ALL_BILINEAR = {"enable": np.ones(MATERIALS, dtype=np.int64),
                "bilinear": np.ones(MATERIALS, dtype=np.int64)}
ALL_NEAREST = {"enable": np.ones(MATERIALS, dtype=np.int64),
               "bilinear": np.zeros(MATERIALS, dtype=np.int64)}


def measurement_inputs(p: TextureSamplerParams, rng: np.random.Generator,
                       repeats: int = 32, n_random: int = 1 << 18) -> dict:
    """Every code of u over one repeat (each with ``repeats`` random v), the same for v,
    and ``n_random`` random fragments."""
    period = np.arange(1 << p.coord_frac, dtype=np.int64)
    u0 = np.tile(period, repeats)
    v0 = rng.integers(0, 1 << p.coord_frac, u0.size)
    rand = random_inputs(p, rng, n_random)
    u = np.concatenate([u0, v0, rand["u"]])
    v = np.concatenate([v0, u0, rand["v"]])
    return {"u": u, "v": v, "material": np.zeros(u.size, dtype=np.int64)}


def _errors(p, inputs, image, quantised=False):
    out = texture_sampler_model(p, inputs, ALL_BILINEAR, image)
    ref = texture_sampler_reference(p, inputs, ALL_BILINEAR, image, quantised=quantised)
    return np.concatenate([np.abs(out[k] - ref[k]) for k in OUTPUTS])  # every channel


def accuracy(p: TextureSamplerParams | None = None, *, seed: int = 2024) -> dict:
    """Bilinear error in 8-bit ulps against float64 filtering of the same texels at the
    exact coordinate, every u (and every v) code over one repeat plus random fragments,
    on a noise image with extreme rows; also at 16 x 16 texels (where the coordinate is
    rounded to the sub-texel grid), and nearest against the float nearest texel."""
    p = p or TextureSamplerParams()
    rng = np.random.default_rng(seed)
    image = random_image(rng, p.map_height, p.map_width)
    inputs = measurement_inputs(p, rng)
    err = _errors(p, inputs, image)
    worst = int(np.argmax(err)) % inputs["u"].size
    near = texture_sampler_model(p, inputs, ALL_NEAREST, image)
    near_ref = texture_sampler_reference(p, inputs, ALL_NEAREST, image)
    near_bad = int(sum(np.count_nonzero(near[k] != near_ref[k]) for k in OUTPUTS))
    small = TextureSamplerParams(coord_width=p.coord_width, coord_frac=p.coord_frac,
                                 map_width=16, map_height=16, subtexel_bits=p.subtexel_bits)
    small_image = random_image(rng, 16, 16)
    small_inputs = measurement_inputs(small, rng, repeats=8)
    small_err = _errors(small, small_inputs, small_image)
    small_q = _errors(small, small_inputs, small_image, quantised=True)
    return {
        "unit": "texture_sampler",
        "formats": {"u": str(p.coord_format), "v": str(p.coord_format),
                    "material": "unsigned 3-bit", "tr": str(TEXEL_CHANNEL),
                    "tg": str(TEXEL_CHANNEL), "tb": str(TEXEL_CHANNEL)},
        "inputs": int(inputs["u"].size),
        "channels_measured": int(err.size),
        "domain": (f"{p.map_width}x{p.map_height} noise map, bilinear: every u code of one "
                   "repeat (x32 random v), every v code (x32 random u), 2^18 random (u, v)"),
        "max_err_ulp": float(err.max()),
        "mean_err_ulp": float(err.mean()),
        "max_abs_err": float(err.max() / 255.0),
        "mean_abs_err": float(err.mean() / 255.0),
        "worst_input": {"u": int(inputs["u"][worst]), "v": int(inputs["v"][worst])},
        "weight_bits": p.weight_bits,
        "nearest_mismatches": near_bad,
        "map_16x16": {"weight_bits": small.weight_bits,
                      "inputs": int(small_inputs["u"].size),
                      "max_err_ulp": float(small_err.max()),
                      "mean_err_ulp": float(small_err.mean()),
                      "max_err_ulp_at_subtexel_grid": float(small_q.max())},
        "map_bits": p.map_bits,
        "rom_bits": 0,
        "multipliers": p.multipliers,
    }
