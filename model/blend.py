"""Colour blending: golden model and float64 reference.

Contract (shared with ``hdl/blend.py``)
---------------------------------------
Semantics (/work/notes/pipeline.md "Shading semantics" step 6), per channel:

    colour = base * T * C + spec + reflectivity * Env,   out = round(255 clamp(colour, 0, 1))

rounded to nearest, ties away from zero (upwards: everything is non-negative).

Inputs (per fragment):

* ``base_r, base_g, base_b``, ``spec_r, spec_g, spec_b``: the lighting stage's colours,
  UQ1.F (F = ``color_frac``, default 11: ``COLOR``);
* ``tr, tg, tb``: the texture colour T, 8 bits; code x stands for x/255 exactly (so 255
  is 1.0: an untextured material's sampler delivers 255);
* ``cr, cg, cb``: the vertex colour C, UQ1.F (1.0 = 2**F when there is none);
* ``er, eg, eb``: the environment colour Env, 8 bits, x/255 (0 without an environment
  map);
* ``material``: 3-bit index; the weight ``reflectivity`` (COLOR UQ1.11, [0, 1]) comes
  from the materials state (the record layout of ``model/lighting.py``; the host sets
  it to 0 for a material without an environment map).

Outputs ``red, green, blue``: 8 bits, 255 = 1.0.

Arithmetic: exact, one rounding
-------------------------------
Because T and Env are x/255, 255 * colour needs no division: in units of 2**-2F,

    Y = base * t * C + (255 spec) 2**F + (reflectivity * e) 2**(2F - 11)

(codes; 2F >= 11 is enforced), all non-negative integers, and

    out = min((Y + 2**(2F-1)) >> 2F, 255),

which is round(255 clamp(colour, 0, 1)) exactly (clamping at the integer 255 and
rounding commute). Every result is correctly rounded; :func:`accuracy` measures it.

Widths (F = 11): base * C is (F+1)x(F+1) -> 2F+2 = 24 bits unsigned; times t (8 bits)
as two limbs of the 24-bit product (17 + 7 bits: operands <= 18 bits), 2F+10 = 32 bits;
255 spec = (spec << 8) - spec, F+9 bits, no multiplier; reflectivity * e, 12x8 -> 20
bits; Y < 2**(2F+11) (33 bits). Multipliers per channel: 1 + 2 (limbs) + 1, 12 in all.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from model.formats import COLOR, DSP_OPERAND_BITS, Fixed, check_width

__all__ = [
    "INPUT_FIELDS",
    "OUTPUT_FIELDS",
    "REFLECTIVITY",
    "BlendParams",
    "accuracy",
    "blend_model",
    "blend_reference",
    "edge_inputs",
    "random_inputs",
]

CHANNELS = "rgb"
INPUT_FIELDS = (*(f"base_{c}" for c in CHANNELS), *(f"spec_{c}" for c in CHANNELS),
                "tr", "tg", "tb", "cr", "cg", "cb", "er", "eg", "eb", "material")
OUTPUT_FIELDS = ("red", "green", "blue")
#: Format of the materials' reflectivity (state).
REFLECTIVITY = COLOR
UNORM8 = Fixed(8, 0, False)
MATERIAL_INDEX = Fixed(3, 0, False)
#: Low limb of the split base * C product (unsigned, also fits a signed 18-bit operand).
LIMB_BITS = DSP_OPERAND_BITS - 1


@dataclass(frozen=True)
class BlendParams:
    """Widths of the blending unit (validated on construction).

    color_frac : F, fraction bits of base, spec and the vertex colour (UQ1.F, F + 1
        bits), in [6, 16] (default 11: ``COLOR``); 2F >= 11 keeps the reflectivity term
        exact, F + 1 <= 17 keeps base * C within two limbs.
    """

    color_frac: int = COLOR.frac

    def __post_init__(self):
        check_width("color_frac", self.color_frac, lo=6, hi=DSP_OPERAND_BITS - 2)

    @property
    def color_format(self) -> Fixed:
        return Fixed(self.color_frac + 1, self.color_frac, False)

    @property
    def bc_bits(self) -> int:  # base * C
        return 2 * (self.color_frac + 1)

    @property
    def limbs(self) -> tuple[tuple[int, int], ...]:
        """(lsb, width) of the limbs of base * C multiplied by t."""
        if self.bc_bits <= DSP_OPERAND_BITS:
            return ((0, self.bc_bits),)
        return ((0, LIMB_BITS), (LIMB_BITS, self.bc_bits - LIMB_BITS))

    @property
    def y_bits(self) -> int:
        return 2 * self.color_frac + 11

    @property
    def multipliers(self) -> list[str]:
        w = self.color_frac + 1
        out = [f"3 x {w}x{w} unsigned (base x C)"]
        out += [f"3 x {b}x8 unsigned (base C [{lsb + b - 1}:{lsb}] x t)" for lsb, b in self.limbs]
        out.append(f"3 x {REFLECTIVITY.width}x8 unsigned (reflectivity x e)")
        return out

    @property
    def multiplier_count(self) -> int:
        return 3 * (2 + len(self.limbs))

    @property
    def input_formats(self) -> dict[str, Fixed]:
        out = {}
        for k in INPUT_FIELDS:
            out[k] = (MATERIAL_INDEX if k == "material" else UNORM8 if k[0] in "te"
                      else self.color_format)
        return out


def _check(p: BlendParams, inputs: dict, state: dict) -> tuple[dict, np.ndarray]:
    v = {k: f.check_codes(np.asarray(inputs[k], dtype=np.int64), k)
         for k, f in p.input_formats.items()}
    refl = REFLECTIVITY.check_codes(np.asarray(state["materials"]["reflectivity"],
                                               dtype=np.int64), "materials.reflectivity")
    if refl.shape != (8,):
        raise ValueError(f"materials.reflectivity has shape {refl.shape}, not (8,)")
    return v, refl


def blend_y(p: BlendParams, inputs: dict, state: dict) -> list[np.ndarray]:
    """Y = 255 colour 2**2F per channel, exact (integer arrays)."""
    v, refl = _check(p, inputs, state)
    F = p.color_frac
    r = refl[v["material"]]
    out = []
    for c in CHANNELS:
        y = (v[f"base_{c}"] * v[f"c{c}"] * v[f"t{c}"] + ((v[f"spec_{c}"] * 255) << F)
             + ((r * v[f"e{c}"]) << (2 * F - REFLECTIVITY.frac)))
        out.append(y)
    return out


def blend_model(p: BlendParams, inputs: dict, state: dict) -> dict:
    """Bit-exact {"red", "green", "blue"} for the integer input arrays and the state
    (only ``state["materials"]["reflectivity"]`` is read)."""
    F2 = 2 * p.color_frac
    return {k: np.minimum((y + (1 << (F2 - 1))) >> F2, 255).astype(np.int64)
            for k, y in zip(OUTPUT_FIELDS, blend_y(p, inputs, state), strict=True)}


def blend_reference(p: BlendParams, inputs: dict, state: dict) -> np.ndarray:
    """255 clamp(colour, 0, 1) in float64, (n, 3): the value before the final rounding."""
    v, refl = _check(p, inputs, state)
    u = p.color_format.ulp
    r = refl[v["material"]] * REFLECTIVITY.ulp
    cols = []
    for c in CHANNELS:
        colour = (v[f"base_{c}"] * u * (v[f"t{c}"] / 255.0) * (v[f"c{c}"] * u)
                  + v[f"spec_{c}"] * u + r * (v[f"e{c}"] / 255.0))
        cols.append(255.0 * np.clip(colour, 0.0, 1.0))
    return np.stack(cols, axis=-1)


def example_state(rng: np.random.Generator | None = None) -> dict:
    """A materials state with reflectivities 0, 1.0, 0.5 and five random values."""
    refl = np.array([0, 1 << REFLECTIVITY.frac, 1 << (REFLECTIVITY.frac - 1), 1, 0, 0, 0, 0])
    rng = rng or np.random.default_rng(0)
    refl[4:] = rng.integers(0, (1 << REFLECTIVITY.frac) + 1, 4)
    return {"materials": {"reflectivity": refl.astype(np.int64)}}


def random_inputs(p: BlendParams, rng: np.random.Generator, n: int) -> dict:
    """Colours mostly in [0, 1] (a quarter over the whole UQ1.F range, a quarter with a
    small base or spec), texture and environment codes uniform; random materials."""
    one = 1 << p.color_frac
    top = p.color_format.max_code
    out = {}
    kind = rng.integers(0, 4, n)
    for k in INPUT_FIELDS:
        if k == "material":
            out[k] = rng.integers(0, 8, n)
        elif k[0] in "te":
            out[k] = rng.integers(0, 256, n)
        else:
            unit = rng.integers(0, one + 1, n)
            small = rng.integers(0, one >> 3, n)
            full = rng.integers(0, top + 1, n)
            out[k] = np.where(kind == 0, full, np.where(kind == 1, small, unit))
    return out


def edge_inputs(p: BlendParams) -> dict:
    """All zero; all maximal (saturates); white texture and vertex colour with base 1.0
    (255); the exact tie spec = 0.5 (127.5 rounds to 128); base just above 1 with T or C
    below 1; each single term at its maximum; every material."""
    one = 1 << p.color_frac
    top = p.color_format.max_code
    base = {k: 0 for k in INPUT_FIELDS}
    rows = []

    def add(**kw):
        row = dict(base)
        for k, val in kw.items():
            for c in CHANNELS:
                row[k.replace("_", f"_{c}") if "_" in k else f"{k}{c}"] = val
        rows.append(row)

    for mat in range(8):
        rows.append({**base, "material": mat})
        add(base_=top, spec_=top, t=255, c=top, e=255)
        rows[-1]["material"] = mat
        add(e=255)
        rows[-1]["material"] = mat
    add(base_=one, t=255, c=one)
    add(base_=one, t=254, c=one)
    add(base_=one, t=255, c=one - 1)
    add(spec_=one >> 1)                # 127.5 -> 128
    add(spec_=(one >> 1) - 1)
    add(spec_=one)
    add(spec_=one + 1)
    add(base_=top, t=128, c=one)       # base > 1 times T < 1
    add(base_=top, t=255, c=one >> 1)
    add(base_=1, t=1, c=1)
    add(t=255, c=one, base_=one >> 1, spec_=one >> 1)
    return {k: np.array([r[k] for r in rows], dtype=np.int64) for k in INPUT_FIELDS}


def _fragments(n: int, **fields) -> dict:
    """n fragments, every field 0 except ``fields``: a name without a channel letter
    ("base_", "spec_", "t", "c", "e") sets all three channels."""
    out = {k: np.zeros(n, dtype=np.int64) for k in INPUT_FIELDS}
    for name, value in fields.items():
        keys = ([name.replace("_", f"_{c}") if "_" in name else f"{name}{c}" for c in CHANNELS]
                if name != "material" else [name])
        for k in keys:
            out[k][:] = value
    return out


def _sweeps(p: BlendParams) -> list[dict]:
    """Exhaustive slices (at F <= 11; wider formats are subsampled to 4096 codes): every
    (base, t) with C = 1.0 and the other terms 0; every spec alone; every (e, material)
    for the example reflectivities; every (base, C), at every third code, with t = 255."""
    one = 1 << p.color_frac
    codes = np.arange(p.color_format.max_code + 1)
    codes = codes[::max(1, codes.size // 4096)]  # every code up to F = 11
    b, t = (a.ravel() for a in np.meshgrid(codes, np.arange(256), indexing="ij"))
    e, m = (a.ravel() for a in np.meshgrid(np.arange(256), np.arange(8), indexing="ij"))
    b3, c3 = (a.ravel() for a in np.meshgrid(codes[::3], codes[::3], indexing="ij"))
    return [_fragments(b.size, base_=b, t=t, c=one),
            _fragments(codes.size, spec_=codes),
            _fragments(e.size, e=e, material=m),
            _fragments(b3.size, base_=b3, c=c3, t=255)]


def accuracy(p: BlendParams | None = None, n: int = 1 << 20, seed: int = 5) -> dict:
    """|out - 255 clamp(colour, 0, 1)| in output ulps (1/255) over the exhaustive
    slices of :func:`_sweeps`, the edges and ``n`` random fragments."""
    p = p or BlendParams()
    state = example_state()
    parts = [*_sweeps(p), edge_inputs(p), random_inputs(p, np.random.default_rng(seed), n)]
    inputs = {k: np.concatenate([d[k] for d in parts]) for k in INPUT_FIELDS}
    out = blend_model(p, inputs, state)
    got = np.stack([out[k] for k in OUTPUT_FIELDS], axis=-1).astype(np.float64)
    ref = blend_reference(p, inputs, state)
    err = np.abs(got - ref).max(axis=1)
    # correctly rounded: exactly round-half-up of the exact rational value
    y = np.stack(blend_y(p, inputs, state), axis=-1)
    F2 = 2 * p.color_frac
    exact = np.minimum(y, 255 << F2)
    scaled = got.astype(np.int64) << F2
    down = scaled <= exact  # out <= value: a tie must have gone up
    rem = np.where(down, exact - scaled, scaled - exact)
    half = 1 << (F2 - 1)
    correct = np.all(np.where(down, rem < half, rem <= half), axis=1)
    worst = int(np.argmax(err))
    fmt = {k: str(f) for k, f in p.input_formats.items()}
    fmt.update(dict.fromkeys(OUTPUT_FIELDS, "UQ8.0 (255 = 1.0)"))
    fmt["reflectivity (state)"] = str(REFLECTIVITY)
    return {
        "unit": "blend",
        "formats": fmt,
        "inputs": int(err.size),
        "domain": ("exhaustive slices (base x t, spec, e x material, base x C at every third "
                   f"code), {len(parts[-2]['tr'])} edge fragments, {n} random"),
        "max_err_ulp": float(err.max()),
        "mean_err_ulp": float(err.mean()),
        "max_abs_err": float(err.max() / 255),
        "mean_abs_err": float(err.mean() / 255),
        "worst_input": {k: int(inputs[k][worst]) for k in INPUT_FIELDS},
        "correctly_rounded_share": float(correct.mean()),
        "saturated_share": float(np.mean(got == 255)),
        "rom_bits": 0,
        "multipliers": p.multipliers,
        "multiplier_count": p.multiplier_count,
    }
