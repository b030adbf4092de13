"""Lighting stage: golden model, per-frame state, float64 reference and cycle model.

Contract (shared with ``hdl/lighting.py``)
------------------------------------------
Per fragment (input fields, formats of ``model/formats.py``):

* ``nx, ny, nz``: N' (the normal after bump), ``VECTOR`` S1.14, not normalised;
* ``rx, ry, rz``: the reflected ray R, the ``RAY_MANT`` mantissas of ReflectedRay (its
  exponent is not needed: only the direction is used);
* ``px, py, pz``: P, ``POSITION`` S9.8, in the same host-scaled frame as the lights;
* ``material``: 3-bit index into the materials state;
* ``dr, dg, db``, ``sr, sg, sb``: the diffuse and specular reflectance-cube colours,
  8 bits, x/255 (used only in "reflectance" mode).

The eye vector E is not an input: the Phong term uses R, which already holds it.

Outputs ``base_r, base_g, base_b`` and ``spec_r, spec_g, spec_b``: ``COLOR`` UQ1.11,
saturating at the largest code (2 - 2**-11), never negative.

Semantics: /work/notes/pipeline.md "Shading semantics" step 5, exactly:

* "directphong" (``mode`` 0): N^ = N'/|N'|, R^ = R/|R|; per enabled light, local:
  L = Lpos - P, d = |L| (in POSITION codes), L^ = L/d, att = 1/(k0 + k1 d + k2 d^2);
  directional: L^ = Lpos/|Lpos|, att = 1. Spot lights: c = -L^.S, spot = c^e if
  c >= cos(cutoff) else 0; others spot = 1. diff = max(N^.L^, 0); spec_i = (N^.L^ > 0) ?
  max(R^.L^, 0)^n : 0. base = emission + global_ambient*mat_ambient + sum_i att spot
  (amb_i mat_ambient + diff light_diffuse_i mat_diffuse); spec = sum_i att spot spec_i
  light_specular_i mat_specular. Vectors of zero length normalise to 0 (so L = 0 gives
  diff = spec = 0, and for a spot light c = 0).
* "reflectance" (``mode`` 1, VISA): base = emission + global_ambient*mat_ambient +
  D*mat_diffuse, spec = S*mat_specular, D = (dr, dg, db)/255, S = (sr, sg, sb)/255.

Per-frame state (:func:`lighting_state` builds it from a ``model.scene.Scene``)
------------------------------------------------------------------------------
A dict of integer codes: ``mode`` (0/1), ``global_ambient`` (3 x COLOR), ``materials``
and ``lights`` (dicts of arrays, one row per record, fields :data:`MATERIAL_FIELDS`,
:data:`LIGHT_FIELDS`). Material index i is the i-th entry of ``Scene.materials``.

Material (8 records): ``emission``, ``ambient``, ``diffuse``, ``specular`` (3 x COLOR
each, [0, 2)), ``shininess`` (PHONG_N, [0, 128]), ``reflectivity`` (COLOR, [0, 1]: the
weight of the environment colour in the blend; 0 when the material has no environment
map), ``flags`` (4 bits: 1 texture, 2 bump map, 4 environment map, 8 bilinear filter:
for the map stages), ``texture_mode`` and ``environment_mode`` (1 bit each, the blend
modes: index into ``model.blend.TEXTURE_MODES`` / ``ENVIRONMENT_MODES``); lighting does
not read the flags or the modes.

Light (8 records): ``enabled``, ``directional``, ``spot`` (1 bit each); ``position``
(3 x 18-bit signed: POSITION codes of a local light in the fragments' frame, or for a
directional light the unit direction towards it in VECTOR codes); ``ambient``,
``diffuse``, ``specular`` (3 x COLOR); attenuation (local lights):
``k0`` in UQ16.16 (32 bits, [0, 65536)), and k1, k2 per POSITION code (and per code
squared) as small floats: ``k1_mant``, ``k2_mant`` 16 bits (0, or in [2**15, 2**16)),
``k1_shift``, ``k2_shift`` 6 bits: k1 = k1_mant 2**(1 - k1_shift) and k2 = k2_mant
2**(1 - k2_shift) per code (per code squared); ``spot_direction`` (3 x VECTOR, unit),
``spot_cos_cutoff`` (UQ1.15, cos of the cutoff in [0, 90] degrees), ``spot_exponent``
(PHONG_N, [0, 128]).

Arithmetic (bit-exact; defaults: V = ``vec_frac`` = 16)
-------------------------------------------------------
1. N^, R^, L^ by the normaliser (``model/normalize.py``) to S1.V: N' at w = 16, R at
   w = 18, L at w = 19 with its length d ~= len_mant 2**-17 2**len_exp and d^2 = s ~=
   sq_mant 2**-17 2**sq_exp (the exact |L|^2 truncated to 18 bits).
2. Attenuation in q = UQ16.16 (32 bits): T1 = k1_mant len_mant (16x18) and T2 = k2_mant
   sq_mant (16x18), each shifted right by r1 = k1_shift - len_exp, r2 = k2_shift - sq_exp
   and rounded; r <= 0 means the term is at least 2**32 q-ulps (both factors are
   normalised): q saturates. q = min(k0 + T1 + T2, 2**32 - 1). Then q is normalised to
   24 bits, Q = (q << lz) >> 8, and the reciprocal divider (``model/reciprocal.py``)
   gives 1/Q = mant 2**-17 2**-shift; att = mant 2**e in ATT = UQ4.14 (18 bits), e = lz +
   5 - shift (rounded to nearest when e < 0); e >= 1 or q = 0 saturates att at its
   largest code (16 - 2**-14). Directional lights: att = 1.0 exactly.
3. Dot products of the S1.V vectors, exact at 2V fraction bits: dN = L^.N^, dR = L^.R^,
   dS = L^.(S << (V - 14)). diff = clamp(round(dN), 0, 1) in UQ1.V; the specular base
   x = clamp(round(dR), 0, 1) and for spot lights c = -dS, cone = c >= cos_cutoff (exact
   compare), x_spot = clamp(round(c), 0, 1), both in UQ1.V: the DirectPhong x.
4. DirectPhong (``model/phong.py``, x in UQ1.V, n in UQ8.4, y in UQ1.15): spec_i =
   (dN > 0) ? phong(x, shininess) : 0; spot = cone ? phong(x_spot, spot_exponent) : 0
   for spot lights, 1.0 otherwise.
5. f = round(att spot) in UQ4.14; fd = round(f diff), fs = round(f spec_i) in UQ4.14;
   per channel A = round(f amb), D = round(fd light_diffuse), S = round(fs
   light_specular) in UQ.20 (every rounding to nearest; values are non-negative).
6. Accumulators (UQ8.20, 28 bits, saturating): A starts at global_ambient, D and S at 0
   (reflectance mode: D and S start at the cube colours x/255 in UQ1.16, 257x + (x >> 7),
   which is round(x 2**16 / 255), and no light adds anything). Each is rounded to an
   18-bit operand in UQ4.14 (saturating at 16 - 2**-14).
7. base = round(emission + mat_ambient A + mat_diffuse D), spec = round(mat_specular S),
   exact sums at 25 fraction bits and one rounding to COLOR, saturating at 4095.

The sums are of non-negative terms, so the saturating accumulation gives the same
result in any order: the model sums light by light, the hardware channel by channel.

Accuracy (measured by :func:`accuracy`, defaults; COLOR ulp 2**-11)
-------------------------------------------------------------------
Over 12 random scenes x 20,000 fragments plus edge fragments (240,577 counted; 0.7%
within 2**-11 of a spot cone's edge or of a terminator, where the float64 decision may
go the other way, are counted apart): base within 1.87 ulp, spec within 6.23 ulp, mean
0.29 ulp, 98.5% of the fragments within 1 ulp; reflectance mode within 0.57 ulp. The
specular (and spot) error grows with the exponent: dy = n x**(n-1) dx amplifies the
unit vectors' 1-ulp error (2**-16) and the DirectPhong base's quantisation (half an
ulp of UQ1.16) up to n = 128 times: spec within 1.05 ulp for shininess up to 16, 1.9
up to 64, 6.2 up to 128 (0.8 of an 8-bit step). With S1.14 vectors (vec_frac = 14)
the specular error is about three times larger. The hardware's saturations (att at 16,
the accumulated terms at 16) are outside the measured domain (att <= 4/3).

Schedule and cost (``hdl/lighting.py`` implements it; :class:`LightingCycleModel`
predicts it): light record l belongs to channel l mod C (C = ``light_channels``); each
enabled light takes one slot of its channel, a spot light two (one for its spot factor,
one for the rest: the paper's "four spot lights or eight local lights" per pass). A
pixel takes K = max(1, max over channels of its slots) clocks ("rounds"); K = 1 in
reflectance mode. :func:`lighting_state` orders the lights to balance the channels.
The schedule (which slot runs in which round, and K) is derived from the state ports
through STATE_SCHEDULE_LEVELS = 6 register stages, and the fields the stage reads by a
record index come from state tables that follow the ports STATE_TABLE_CLOCKS = 10
clocks behind, so the stage takes no pixel in the first STATE_SETTLE = 9 clocks after
reset, and the state must be in place STATE_SETTLE clocks before a pixel arrives.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np

from model.blend import ENVIRONMENT_MODES, TEXTURE_MODES
from model.formats import (
    COLOR,
    PHONG_N,
    POSITION,
    RAY_MANT,
    VECTOR,
    Fixed,
    bit_length,
    check_width,
    round_half_up,
    round_shift,
)
from model.normalize import (
    NormalizeParams,
    internals_unchecked,
    length_outputs,
    unit_components,
)
from model.phong import PhongParams, phong_table, phong_unchecked
from model.reciprocal import ReciprocalParams, reciprocal_unchecked

__all__ = [
    "ACC_FRAC",
    "ATT",
    "INPUT_FIELDS",
    "LIGHTS",
    "LIGHT_FIELDS",
    "MATERIALS",
    "MATERIAL_FIELDS",
    "MODES",
    "OUTPUT_CREDITS",
    "OUTPUT_FIELDS",
    "Q_FORMAT",
    "STATE_SCHEDULE_LEVELS",
    "STATE_SCRUB_LEVELS",
    "STATE_SETTLE",
    "STATE_TABLE_CLOCKS",
    "LightingCycleModel",
    "LightingParams",
    "accuracy",
    "check_state",
    "edge_inputs",
    "expand_unorm8",
    "lighting_model",
    "lighting_reference",
    "lighting_state",
    "random_inputs",
    "random_scene",
    "rounds",
    "schedule",
    "state_records",
]

#: Light and material records per frame.
LIGHTS = 8
MATERIALS = 8
#: "directphong" is mode 0, "reflectance" mode 1.
MODES = ("directphong", "reflectance")

#: Attenuation denominator q = k0 + k1 d + k2 d^2.
Q_FORMAT = Fixed(32, 16, False)  # UQ16.16
#: Attenuation factor 1/q and the light factors f = att spot, f diff, f spec.
ATT = Fixed(18, 14, False)  # UQ4.14, [0, 16)
#: Cosine of the spot cutoff.
COS = Fixed(16, 15, False)  # UQ1.15
#: Accumulators of the per-light terms (A, D, S), saturating.
ACC_FRAC = 20
ACC_BITS = 28  # UQ8.20
#: Operands of the final material products (the accumulators rounded).
OPERAND = Fixed(18, 14, False)  # UQ4.14
FLAG = Fixed(1, 0, False)
K_MANT = Fixed(16, 0, False)
K_SHIFT = Fixed(6, 0, False)
#: Material flags (bits of ``flags``).
FLAG_TEXTURE, FLAG_BUMP, FLAG_ENVIRONMENT, FLAG_BILINEAR = 1, 2, 4, 8

#: field -> (format, components)
MATERIAL_FIELDS: dict[str, tuple[Fixed, int]] = {
    "emission": (COLOR, 3),
    "ambient": (COLOR, 3),
    "diffuse": (COLOR, 3),
    "specular": (COLOR, 3),
    "shininess": (PHONG_N, 1),
    "reflectivity": (COLOR, 1),
    "flags": (Fixed(4, 0, False), 1),
    "texture_mode": (FLAG, 1),
    "environment_mode": (FLAG, 1),
}
LIGHT_FIELDS: dict[str, tuple[Fixed, int]] = {
    "enabled": (FLAG, 1),
    "directional": (FLAG, 1),
    "spot": (FLAG, 1),
    "position": (POSITION, 3),
    "ambient": (COLOR, 3),
    "diffuse": (COLOR, 3),
    "specular": (COLOR, 3),
    "k0": (Q_FORMAT, 1),
    "k1_mant": (K_MANT, 1),
    "k1_shift": (K_SHIFT, 1),
    "k2_mant": (K_MANT, 1),
    "k2_shift": (K_SHIFT, 1),
    "spot_direction": (VECTOR, 3),
    "spot_cos_cutoff": (COS, 1),
    "spot_exponent": (PHONG_N, 1),
}

INPUT_FIELDS = ("nx", "ny", "nz", "rx", "ry", "rz", "px", "py", "pz", "material",
                "dr", "dg", "db", "sr", "sg", "sb")
OUTPUT_FIELDS = ("base_r", "base_g", "base_b", "spec_r", "spec_g", "spec_b")
UNORM8 = Fixed(8, 0, False)
MATERIAL_INDEX = Fixed(3, 0, False)
INPUT_FORMATS: dict[str, Fixed] = {
    **dict.fromkeys(("nx", "ny", "nz"), VECTOR),
    **dict.fromkeys(("rx", "ry", "rz"), RAY_MANT),
    **dict.fromkeys(("px", "py", "pz"), POSITION),
    "material": MATERIAL_INDEX,
    **dict.fromkeys(("dr", "dg", "db", "sr", "sg", "sb"), UNORM8),
}


@dataclass(frozen=True)
class LightingParams:
    """Elaboration parameters of the lighting stage (validated on construction).

    light_channels : C, parallel light channels, one of 1, 2, 4, 8; light record l is
        handled by channel l mod C, one slot per clock.
    vec_frac : V, fraction bits of the unit vectors N^, R^, L^ (S1.V) and of the
        DirectPhong base x (UQ1.V), in [14, 16].
    norm_index_bits : log2 of the rsqrt segments per octave of the three normalisers,
        in [6, 10].
    """

    light_channels: int = 2
    vec_frac: int = 16
    norm_index_bits: int = 8

    def __post_init__(self):
        c = self.light_channels
        if not isinstance(c, int) or isinstance(c, bool):
            raise TypeError(f"light_channels must be an int, not {type(c).__name__} {c!r}")
        if c not in (1, 2, 4, 8):
            raise ValueError(f"light_channels must be one of 1, 2, 4, 8, not {c}")
        check_width("vec_frac", self.vec_frac, lo=14, hi=16)
        check_width("norm_index_bits", self.norm_index_bits, lo=6, hi=10)

    @cached_property
    def norm_n(self) -> NormalizeParams:
        return NormalizeParams(width=VECTOR.width, out_frac=self.vec_frac,
                               index_bits=self.norm_index_bits)

    @cached_property
    def norm_r(self) -> NormalizeParams:
        return NormalizeParams(width=RAY_MANT.width, out_frac=self.vec_frac,
                               index_bits=self.norm_index_bits)

    @cached_property
    def norm_l(self) -> NormalizeParams:
        return NormalizeParams(width=POSITION.width + 1, out_frac=self.vec_frac,
                               index_bits=self.norm_index_bits, with_length=True)

    @cached_property
    def phong(self) -> PhongParams:
        return PhongParams(x_frac=self.vec_frac)

    @cached_property
    def recip(self) -> ReciprocalParams:
        return ReciprocalParams()

    @property
    def lights_per_channel(self) -> int:
        return LIGHTS // self.light_channels

    @property
    def max_rounds(self) -> int:
        return 2 * self.lights_per_channel

    @property
    def att_exp_offset(self) -> int:
        """e = lz + offset - shift: ATT frac - F + QF - (32 - recip width)."""
        return (ATT.frac - self.recip.out_frac + Q_FORMAT.frac
                - (Q_FORMAT.width - self.recip.width))

    # ---- resources
    @property
    def shared_multipliers(self) -> int:
        return self.norm_n.multiplier_count + self.norm_r.multiplier_count + 9

    @property
    def channel_multipliers(self) -> int:
        # L normaliser, k1 d and k2 d^2, reciprocal, 2 x 3 dot products, DirectPhong,
        # f, f diff, f spec, 9 colour products
        return self.norm_l.multiplier_count + 2 + 1 + 6 + 4 + 3 + 9

    @property
    def multiplier_count(self) -> int:
        return self.shared_multipliers + self.light_channels * self.channel_multipliers

    @property
    def rom_bits(self) -> int:
        return (self.norm_n.rom_bits + self.norm_r.rom_bits + self.light_channels * (
            self.norm_l.rom_bits + self.phong.rom_bits + self.recip.rom_bits))


# ---------------------------------------------------------------------------------------
# State

def _empty_state() -> dict:
    return {
        "mode": 0,
        "global_ambient": np.zeros(3, dtype=np.int64),
        "materials": {k: np.zeros((MATERIALS, n) if n > 1 else MATERIALS, dtype=np.int64)
                      for k, (_, n) in MATERIAL_FIELDS.items()},
        "lights": {k: np.zeros((LIGHTS, n) if n > 1 else LIGHTS, dtype=np.int64)
                   for k, (_, n) in LIGHT_FIELDS.items()},
    }


def check_state(state: dict) -> dict:
    """Raise ``ValueError`` naming the field if any state code or shape is wrong."""
    if state.get("mode") not in (0, 1):
        raise ValueError(f"state mode must be 0 (directphong) or 1 (reflectance), not "
                         f"{state.get('mode')!r}")
    COLOR.check_codes(np.asarray(state["global_ambient"]), "global_ambient")
    if np.shape(state["global_ambient"]) != (3,):
        raise ValueError("global_ambient must have 3 components")
    for group, fields, count in (("materials", MATERIAL_FIELDS, MATERIALS),
                                 ("lights", LIGHT_FIELDS, LIGHTS)):
        for name, (fmt, n) in fields.items():
            a = np.asarray(state[group][name])
            want = (count, n) if n > 1 else (count,)
            if a.shape != want:
                raise ValueError(f"{group}.{name} has shape {a.shape}, not {want}")
            fmt.check_codes(a, f"{group}.{name}")
    return state


def state_records(state: dict) -> dict:
    """The state as the HDL ports take it (``ctx.set`` values): lists of dicts."""
    def rec(group, fields, i):
        return {k: ([int(v) for v in state[group][k][i]] if n > 1 else int(state[group][k][i]))
                for k, (_, n) in fields.items()}
    return {
        "mode": int(state["mode"]),
        "global_ambient": [int(v) for v in state["global_ambient"]],
        "materials": [rec("materials", MATERIAL_FIELDS, i) for i in range(MATERIALS)],
        "lights": [rec("lights", LIGHT_FIELDS, i) for i in range(LIGHTS)],
    }


def schedule(state: dict, light_channels: int) -> list[list[tuple[int, int]]]:
    """Per channel, the (light record, phase) of each slot in order: phase 0 is a spot
    light's spot factor, phase 1 the light's terms. Empty in reflectance mode."""
    lights = state["lights"]
    out = []
    for c in range(light_channels):
        slots = []
        if state["mode"] == 0:
            for light in range(c, LIGHTS, light_channels):
                if lights["enabled"][light]:
                    if lights["spot"][light]:
                        slots.append((light, 0))
                    slots.append((light, 1))
        out.append(slots)
    return out


def rounds(state: dict, light_channels: int) -> int:
    """K: clocks a pixel takes in the lighting stage (at least 1)."""
    return max(1, max(len(s) for s in schedule(state, light_channels)))


def _color_codes(values, what: str, hi: float | None = None) -> np.ndarray:
    v = np.asarray(values, dtype=np.float64)
    top = COLOR.max_code * COLOR.ulp if hi is None else hi
    if np.any(~np.isfinite(v)) or np.any(v < 0) or np.any(v > top):
        raise ValueError(f"{what} = {v.tolist()} is outside [0, {top:g}]")
    return COLOR.from_float(v)


def _k_float(k: float) -> tuple[int, int]:
    """(mant, shift) with k ~= mant 2**(1 - shift), mant in [2**15, 2**16) or 0."""
    if k == 0:
        return 0, 0
    ex = int(np.floor(np.log2(k)))
    mant = int(np.floor(k * 2.0 ** (15 - ex) + 0.5))
    if mant == 1 << 16:
        mant, ex = 1 << 15, ex + 1
    shift = 16 - ex  # k = mant 2**(ex - 15) = mant 2**(1 - shift)
    if shift < 0:  # any non-zero distance saturates q anyway: same behaviour
        return mant, 0
    if shift >= 1 << K_SHIFT.width:  # below 2**-47 per code: negligible
        return 0, 0
    return mant, shift


def _unit(v: np.ndarray, what: str) -> np.ndarray:
    n = float(np.linalg.norm(v))
    if not np.isfinite(n) or n == 0:
        raise ValueError(f"{what} {np.asarray(v).tolist()} has no direction")
    return VECTOR.from_float(np.asarray(v, dtype=np.float64) / n)


def lighting_state(scene, position_scale: float, *, origin=None, rotation=None,
                   light_channels: int = 2) -> dict:
    """Quantise a ``model.scene.Scene`` into the lighting state (integer codes).

    Positions: p_frame = rotation @ (p_world - origin) * position_scale, in POSITION
    codes (S9.8), the frame of the fragments' P; ``origin`` defaults to the camera's
    eye and ``rotation`` to the identity (world-aligned axes, so cube maps keep their
    world orientation). Directions (directional lights, spot directions) are rotated
    and normalised. Attenuation constants are converted to per-POSITION-code units,
    k1 / (position_scale 256) and k2 / (position_scale 256)^2.
    The lights are placed in the records so that ``light_channels`` channels carry
    about equal slot counts (:func:`schedule`); unused records are disabled.
    Raises ``ValueError`` for more than 8 materials or lights, colours outside
    [0, 2 - 2**-11] (reflectivity outside [0, 1]), shininess or spot exponent outside
    [0, 128], a spot cutoff other than 180 outside [0, 90], negative or all-zero
    attenuation of a local light, k0 >= 65536, or a light outside the POSITION range.
    """
    LightingParams(light_channels=light_channels)  # validates the channel count
    if not position_scale > 0 or not np.isfinite(position_scale):
        raise ValueError(f"position_scale must be positive, not {position_scale!r}")
    origin = np.asarray(scene.camera.eye if origin is None else origin, dtype=np.float64)
    rot = np.eye(3) if rotation is None else np.asarray(rotation, dtype=np.float64)
    if rot.shape != (3, 3):
        raise ValueError(f"rotation must be 3x3, not {rot.shape}")
    st = _empty_state()
    if scene.lighting not in MODES:
        raise ValueError(f"scene lighting {scene.lighting!r} is not one of {MODES}")
    st["mode"] = MODES.index(scene.lighting)
    st["global_ambient"] = _color_codes(scene.global_ambient, "global_ambient")
    if len(scene.materials) > MATERIALS:
        raise ValueError(f"{len(scene.materials)} materials; the hardware holds {MATERIALS}")
    mats = st["materials"]
    for i, (name, mat) in enumerate(scene.materials.items()):
        for k in ("emission", "ambient", "diffuse", "specular"):
            mats[k][i] = _color_codes(getattr(mat, k), f"material {name!r} {k}")
        if not 0 <= mat.shininess <= 128:
            raise ValueError(f"material {name!r} shininess {mat.shininess} is outside [0, 128]")
        mats["shininess"][i] = PHONG_N.from_float(mat.shininess)
        refl = mat.reflectivity if mat.environment else 0.0
        mats["reflectivity"][i] = _color_codes(refl, f"material {name!r} reflectivity", 1.0)
        mats["flags"][i] = ((FLAG_TEXTURE if mat.texture else 0) | (FLAG_BUMP if mat.bump else 0)
                            | (FLAG_ENVIRONMENT if mat.environment else 0)
                            | (FLAG_BILINEAR if mat.filter == "bilinear" else 0))
        for k, names in (("texture_mode", TEXTURE_MODES), ("environment_mode", ENVIRONMENT_MODES)):
            if getattr(mat, k) not in names:
                raise ValueError(f"material {name!r} {k} {getattr(mat, k)!r} is not one of {names}")
            mats[k][i] = names.index(getattr(mat, k))
    if len(scene.lights) > LIGHTS:
        raise ValueError(f"{len(scene.lights)} lights; the hardware holds {LIGHTS} per pass")
    lt = st["lights"]
    cost = [2 if light.spot_cutoff_deg != 180 else 1 for light in scene.lights]
    for rec, i in _placement(cost, light_channels).items():
        light = scene.lights[i]
        what = f"light {i}"
        pos = np.asarray(light.position, dtype=np.float64)
        if pos.shape != (4,):
            raise ValueError(f"{what} position must be homogeneous (4,), not {pos.shape}")
        lt["enabled"][rec] = 1
        if pos[3] == 0:
            lt["directional"][rec] = 1
            lt["position"][rec] = _unit(rot @ pos[:3], f"{what} direction")
        else:
            frame = rot @ (pos[:3] / pos[3] - origin) * position_scale
            try:
                lt["position"][rec] = POSITION.from_float(frame)
            except ValueError:
                raise ValueError(f"{what} at {frame.tolist()} (scaled) is outside the "
                                 f"POSITION range {POSITION.describe()}") from None
            k0, k1, k2 = (float(k) for k in light.attenuation)
            if min(k0, k1, k2) < 0 or not np.isfinite(k0 + k1 + k2):
                raise ValueError(f"{what} attenuation {light.attenuation} has a negative term")
            if k0 == k1 == k2 == 0:
                raise ValueError(f"{what} attenuation is all zero (1/0)")
            if k0 >= 1 << 16:
                raise ValueError(f"{what} k0 = {k0} is outside [0, 65536)")
            lt["k0"][rec] = Q_FORMAT.from_float(k0)
            unit = position_scale * (1 << POSITION.frac)
            lt["k1_mant"][rec], lt["k1_shift"][rec] = _k_float(k1 / unit)
            lt["k2_mant"][rec], lt["k2_shift"][rec] = _k_float(k2 / unit ** 2)
        for k in ("ambient", "diffuse", "specular"):
            lt[k][rec] = _color_codes(getattr(light, k), f"{what} {k}")
        if light.spot_cutoff_deg != 180:
            if not 0 <= light.spot_cutoff_deg <= 90:
                raise ValueError(f"{what} spot cutoff {light.spot_cutoff_deg} is neither 180 "
                                 "nor in [0, 90]")
            if not 0 <= light.spot_exponent <= 128:
                raise ValueError(f"{what} spot exponent {light.spot_exponent} is outside "
                                 "[0, 128]")
            lt["spot"][rec] = 1
            lt["spot_direction"][rec] = _unit(rot @ np.asarray(light.spot_direction),
                                              f"{what} spot direction")
            lt["spot_cos_cutoff"][rec] = COS.from_float(
                max(np.cos(np.radians(light.spot_cutoff_deg)), 0.0))
            lt["spot_exponent"][rec] = PHONG_N.from_float(light.spot_exponent)
    return check_state(st)


def _placement(cost: list[int], channels: int) -> dict[int, int]:
    """record -> light: the costliest lights first, each to the least loaded channel
    with a free record (record c + channels * t belongs to channel c)."""
    per = LIGHTS // channels
    load, used = [0] * channels, [0] * channels
    out = {}
    for i in sorted(range(len(cost)), key=lambda j: -cost[j]):
        c = min((ch for ch in range(channels) if used[ch] < per), key=lambda ch: (load[ch], ch))
        out[c + channels * used[c]] = i
        used[c] += 1
        load[c] += cost[i]
    return out


# ---------------------------------------------------------------------------------------
# Bit-exact model

def expand_unorm8(x: np.ndarray) -> np.ndarray:
    """x/255 in UQ1.16, round(x 2**16 / 255) = 257 x + (x >> 7): 255 gives 1.0 exactly."""
    x = np.asarray(x, dtype=np.int64)
    return 257 * x + (x >> 7)


def _check_inputs(inputs: dict) -> dict:
    return {k: fmt.check_codes(np.asarray(inputs[k], dtype=np.int64), k)
            for k, fmt in INPUT_FORMATS.items()}


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _clamp_unit(x, V):
    # = clip(round_shift(x, V), 0, 2**V): a negative x rounds to <= 0 and clips to 0 either
    # way, and for x >= 0 round_shift is half-up
    t = round_half_up(np.maximum(x, 0), V)
    return np.minimum(t, 1 << V, out=t)


def _attenuation(p: LightingParams, it: dict, rec: int, lights: dict) -> np.ndarray:
    """att of every fragment from the L normaliser's internals ``it``."""
    qmax = Q_FORMAT.max_code
    k1, k2 = lights["k1_mant"][rec], lights["k2_mant"][rec]
    if k1 == 0 and k2 == 0:  # q = k0 everywhere: one attenuation for all
        att = _attenuation_of(p, np.array([min(lights["k0"][rec], qmax)], dtype=np.int64))
        return np.full(it["s"].shape, att[0], dtype=np.int64)

    def term(mant, shift, m, e):
        if mant == 0:  # every product is 0
            return 0
        prod = mant * m
        r = shift - e
        return np.where(prod == 0, 0, np.where(r <= 0, qmax, round_shift(prod, np.maximum(r, 1))))

    t1 = 0
    if k1:
        lo = length_outputs(it)
        t1 = term(k1, lights["k1_shift"][rec], lo["len_mant"], lo["len_exp"])
    t2 = term(k2, lights["k2_shift"][rec], it["m1c"], it["bs"])
    return _attenuation_of(p, np.minimum(lights["k0"][rec] + t1 + t2, qmax))


def _attenuation_of(p: LightingParams, q: np.ndarray) -> np.ndarray:
    """att = 1/q for the attenuation denominators q (Q_FORMAT codes)."""
    lz = Q_FORMAT.width - bit_length(q, nonnegative=True)  # the frexp exponent of q
    qn = (q << lz) >> (Q_FORMAT.width - p.recip.width)  # q = 0: 0 << 32 is 0
    rec_out = reciprocal_unchecked(p.recip, qn)
    e = lz + p.att_exp_offset - rec_out["shift"]
    att = round_shift(rec_out["mant"], np.maximum(-e, 0))
    return np.where((rec_out["zero"] == 1) | (e >= 1), ATT.max_code, att)


def light_terms(p: LightingParams, v: dict, state: dict, rec: int, nh, rh,
                shin=None) -> dict:
    """The contributions (A, D, S: three channels each, UQ.20) of light record ``rec``
    to every fragment, and the intermediates (for the tests). ``shin``: the fragments'
    shininess codes, if already looked up. A colour component of 0 contributes 0, and
    is returned as None (nothing to add)."""
    V = p.vec_frac
    lights, mats = state["lights"], state["materials"]
    shape = v["px"].shape
    pos = lights["position"][rec]
    if lights["directional"][rec]:
        lv = [np.broadcast_to(np.int64(pos[j]), shape) for j in range(3)]
    else:
        lv = [pos[j] - v[k] for j, k in enumerate(("px", "py", "pz"))]
    # |L| <= 2 (2**17) - 1: the normaliser's clamp of its most negative code never acts
    assert p.norm_l.max_mag >= (1 << POSITION.width) - 1
    it = internals_unchecked(p.norm_l, lv)
    lh = unit_components(p.norm_l, it)
    if lights["directional"][rec]:
        att = np.full(shape, 1 << ATT.frac, dtype=np.int64)
    else:
        att = _attenuation(p, it, rec, lights)
    d_n, d_r = _dot(lh, nh), _dot(lh, rh)
    diff = _clamp_unit(d_n, V)
    x = _clamp_unit(d_r, V)
    if x.size >= TABULATE:  # x**n of every x in [0, 1.0] for each material's n
        size = p.phong.x_one + 1
        y_spec = _phong_by_material(p.phong, tuple(mats["shininess"].tolist())).take(
            v["material"] * size + x)
    else:
        if shin is None:
            shin = mats["shininess"][v["material"]]
        y_spec = phong_unchecked(p.phong, x, shin)
    spec = np.where(d_n > 0, y_spec, 0)
    if lights["spot"][rec]:
        sd = [np.int64(c) << (V - VECTOR.frac) for c in lights["spot_direction"][rec]]
        c = -_dot(lh, sd)
        cone = c >= np.int64(lights["spot_cos_cutoff"][rec]) << (2 * V - COS.frac)
        x, n = _clamp_unit(c, V), int(lights["spot_exponent"][rec])
        y_spot = (phong_table(p.phong, n).take(x) if x.size >= TABULATE
                  else phong_unchecked(p.phong, x, np.int64(n)))
        spot = np.where(cone, y_spot, 0)
        f = round_half_up(att * spot, 15)
    else:
        spot = np.full(shape, 1 << 15, dtype=np.int64)
        f = att  # round_shift(att * 2**15, 15) is att: att >= 0, nothing to round
    # every factor and colour from here on is >= 0 (att, spot, diff, spec and the
    # colour codes are unsigned), so round_shift is round_half_up
    fd = round_half_up(f * diff, V)
    fs = round_half_up(f * spec, 15)
    sh = ATT.frac + COLOR.frac - ACC_FRAC

    def color(factor, key):
        # per channel; equal components give the same term (computed once)
        terms = {int(c): round_half_up(factor * c, sh) for c in set(lights[key][rec]) if c}
        return [terms.get(int(c)) for c in lights[key][rec]]

    return {
        "A": color(f, "ambient"), "D": color(fd, "diffuse"), "S": color(fs, "specular"),
        "att": att, "spot": spot, "f": f, "diff": diff, "spec": spec, "lh": lh,
    }


#: Fragment count from which DirectPhong's x**n is looked up in tables of the model
#: (phong_table: the same bits) rather than computed per fragment.
TABULATE = 1 << 14


@lru_cache(maxsize=16)
def _phong_by_material(pp: PhongParams, shininess: tuple[int, ...]) -> np.ndarray:
    """phong_table of each material's shininess, end to end: [m * (x_one + 1) + x]."""
    t = np.concatenate([phong_table(pp, n) for n in shininess])
    t.setflags(write=False)  # shared by every caller (and thread)
    return t


def lighting_model(p: LightingParams, inputs: dict, state: dict) -> dict:
    """Bit-exact {"base_r", ..., "spec_b"} for the integer input arrays and the state."""
    v = _check_inputs(inputs)
    check_state(state)
    return lighting_unchecked(p, v, state)


def lighting_unchecked(p: LightingParams, v: dict, state: dict) -> dict:
    """lighting_model of int64 inputs already known to be in range, and of a checked
    state. The reflectance mode reads neither the vectors nor the positions; in
    directphong mode, dr .. sb are not read."""
    mats = state["materials"]
    mat = v["material"]
    acc_max = (1 << ACC_BITS) - 1
    ga = state["global_ambient"]
    # the accumulators start as numbers (the same for every fragment) and become arrays
    # when a term is added
    acc = {"A": [int(ga[j]) << (ACC_FRAC - COLOR.frac) for j in range(3)],
           "D": [0, 0, 0], "S": [0, 0, 0]}
    if state["mode"] == 1:
        for j, ch in enumerate("rgb"):
            acc["D"][j] = expand_unorm8(v[f"d{ch}"]) << (ACC_FRAC - 16)
            acc["S"][j] = expand_unorm8(v[f"s{ch}"]) << (ACC_FRAC - 16)
    elif np.any(state["lights"]["enabled"]):  # (N^ and R^ are only read by the lights)
        nh = _unit_codes(p.norm_n, v, ("nx", "ny", "nz"))
        rh = _unit_codes(p.norm_r, v, ("rx", "ry", "rz"))
        shin = mats["shininess"][mat] if mat.size < TABULATE else None
        for rec in range(LIGHTS):
            if state["lights"]["enabled"][rec]:
                t = light_terms(p, v, state, rec, nh, rh, shin)
                for key in "ADS":
                    a = acc[key]
                    for j in range(3):
                        if t[key][j] is None:
                            continue
                        if isinstance(a[j], np.ndarray):  # a sum made here: add in place
                            a[j] += t[key][j]
                        else:
                            a[j] = a[j] + t[key][j]
    out = {}
    sh = ACC_FRAC - OPERAND.frac
    # accumulators, material colours and their products are all >= 0: half-up rounding
    for j, ch in enumerate("rgb"):
        op = {key: np.minimum(round_half_up(np.minimum(acc[key][j], acc_max), sh),
                              OPERAND.max_code) for key in "ADS"}
        col = {k: mats[k][:, j].take(mat) for k in ("emission", "ambient", "diffuse",
                                                     "specular")}
        base = ((col["emission"] << OPERAND.frac) + col["ambient"] * op["A"]
                + col["diffuse"] * op["D"])
        out[f"base_{ch}"] = np.minimum(round_half_up(base, OPERAND.frac), COLOR.max_code)
        out[f"spec_{ch}"] = np.minimum(round_half_up(col["specular"] * op["S"],
                                                     OPERAND.frac), COLOR.max_code)
    return {k: out[k] for k in OUTPUT_FIELDS}


def _unit_codes(np_: NormalizeParams, v: dict, keys) -> list[np.ndarray]:
    """(ux, uy, uz) of the normaliser for in-range components (its checks skipped)."""
    return unit_components(np_, internals_unchecked(np_, [np.maximum(v[k], -np_.max_mag)
                                                          for k in keys]))


# ---------------------------------------------------------------------------------------
# float64 reference

def _unit_f(vec: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(vec, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, vec / np.where(n > 0, n, 1.0), 0.0)


def lighting_reference(p: LightingParams, inputs: dict, state: dict) -> dict:
    """The lighting equation in float64 from the same input codes and decoded state.

    Returns {"base": (n, 3), "spec": (n, 3)} clipped to [0, COLOR max], and the margins
    to the equation's discontinuities: "cone_margin" (smallest |c - cos_cutoff| over
    enabled spot lights) and "terminator_margin" (smallest |N^.L^| over enabled lights
    with a specular colour), inf where there is none.
    """
    v = _check_inputs(inputs)
    st = check_state(state)
    n = v["px"].shape[0]
    col = COLOR.ulp
    vec = np.stack([v[k] for k in ("nx", "ny", "nz")], -1).astype(np.float64)
    ray = np.stack([v[k] for k in ("rx", "ry", "rz")], -1).astype(np.float64)
    # the normaliser clamps the most negative code (documented): so does the reference
    vec = np.maximum(vec, -p.norm_n.max_mag)
    ray = np.maximum(ray, -p.norm_r.max_mag)
    nh, rh = _unit_f(vec), _unit_f(ray)
    P = np.stack([v[k] for k in ("px", "py", "pz")], -1).astype(np.float64)
    mats, lights = st["materials"], st["lights"]
    mat = v["material"]
    ma = mats["ambient"][mat] * col
    md = mats["diffuse"][mat] * col
    ms = mats["specular"][mat] * col
    em = mats["emission"][mat] * col
    ga = st["global_ambient"] * col
    base = em + ga * ma
    spec = np.zeros((n, 3))
    cone_m = np.full(n, np.inf)
    term_m = np.full(n, np.inf)
    if st["mode"] == 1:
        base = base + np.stack([v[f"d{c}"] for c in "rgb"], -1) / 255.0 * md
        spec = np.stack([v[f"s{c}"] for c in "rgb"], -1) / 255.0 * ms
    else:
        shin = mats["shininess"][mat] * PHONG_N.ulp
        for rec in range(LIGHTS):
            if not lights["enabled"][rec]:
                continue
            pos = lights["position"][rec].astype(np.float64)
            if lights["directional"][rec]:
                lh = np.broadcast_to(_unit_f(pos[None, :]), (n, 3))
                att = np.ones(n)
            else:
                L = pos[None, :] - P
                d = np.linalg.norm(L, axis=-1)
                lh = _unit_f(L)
                k1 = lights["k1_mant"][rec] * 2.0 ** (1 - int(lights["k1_shift"][rec]))
                k2 = lights["k2_mant"][rec] * 2.0 ** (1 - int(lights["k2_shift"][rec]))
                q = lights["k0"][rec] * Q_FORMAT.ulp + k1 * d + k2 * d * d
                with np.errstate(divide="ignore"):
                    att = 1.0 / q
            if lights["spot"][rec]:
                sd = lights["spot_direction"][rec] * VECTOR.ulp
                c = -np.sum(lh * sd, axis=-1)
                cos_c = lights["spot_cos_cutoff"][rec] * COS.ulp
                e = lights["spot_exponent"][rec] * PHONG_N.ulp
                spot = np.where(c >= cos_c, np.power(np.maximum(c, 0.0), e), 0.0)
                cone_m = np.minimum(cone_m, np.abs(c - cos_c))
            else:
                spot = np.ones(n)
            dn = np.sum(nh * lh, axis=-1)
            diff = np.maximum(dn, 0.0)
            x = np.maximum(np.sum(rh * lh, axis=-1), 0.0)
            sp = np.where(dn > 0, np.power(x, shin), 0.0)
            if np.any(lights["specular"][rec]):
                term_m = np.minimum(term_m, np.abs(dn))
            fa = (att * spot)[:, None]
            base = base + fa * (lights["ambient"][rec] * col * ma
                                + diff[:, None] * lights["diffuse"][rec] * col * md)
            spec = spec + fa * sp[:, None] * lights["specular"][rec] * col * ms
    top = COLOR.max_code * col
    return {"base": np.clip(base, 0.0, top), "spec": np.clip(spec, 0.0, top),
            "cone_margin": cone_m, "terminator_margin": term_m}


# ---------------------------------------------------------------------------------------
# Cycle model

#: Register stages from the state ports to the schedule (``hdl/lighting.py``: the
#: enabled and spot bits of every slot, their ranks as a prefix sum of log2(16) levels
#: over a channel's slots, the largest count as a tree of log2(C) levels, K - 1), so 6
#: at every C.
STATE_SCHEDULE_LEVELS = 2 + (2 * LIGHTS - 1).bit_length()
#: Clocks from a change of the state ports to state tables that hold it
#: (``hdl.lighting.state_table``, the copies of the light and material fields that
#: the stage reads by an index: a scrub's STATE_SCRUB_LEVELS = 2 registered levels of
#: multiplexers of the 8 records, 4:1 then 2:1, then one write a clock for each
#: record): 10.
STATE_SCRUB_LEVELS = 2
STATE_TABLE_CLOCKS = STATE_SCRUB_LEVELS + max(LIGHTS, MATERIALS)
#: The clocks after reset in which the stage takes no pixel, and the clocks the state
#: must be in place before a pixel arrives: the schedule's registers must hold it, and
#: the state tables by the time a pixel reads its light position, the clock after it
#: was taken: 9.
STATE_SETTLE = max(STATE_SCHEDULE_LEVELS, STATE_TABLE_CLOCKS - 1)

#: Words of the lighting stage's output FIFO, and so the most pixels it holds at once
#: (``hdl/lighting.py``, "Flow"): more than the 55 clocks a pixel holds its credit at
#: K = 1 (taken, 52 stages, two clocks through the FIFO, out), so that a stage whose
#: output is ready takes a pixel at every clock; 63 + 1 for the output register is a
#: 64-word FIFO, and the fragment stage's side FIFO around it has 64 words.
OUTPUT_CREDITS = 63


class LightingCycleModel:
    """Predicts the stream outputs of the lighting stage, clock by clock.

    The stage (``hdl/lighting.py``, "Flow") is a pipeline of ``latency`` stages that
    advances at every clock, whose first stage issues each accepted pixel ``rounds``
    times on consecutive clocks (while the pixel in stage 1 has rounds left, ``i.ready``
    is low and the next round enters instead of a new pixel). A pixel's last round,
    leaving the last stage, is written into the output FIFO
    (``amaranth.lib.fifo.SyncFIFOBuffered`` of depth ``credits + 1``: ``credits`` words
    of memory, read ahead into an output register, ``o.valid`` its valid bit), and
    ``i.ready`` is also low while ``credits`` pixels are counted in the stage (taken,
    not yet out of ``o``), and in the first ``settle`` clocks after reset (the
    hardware's STATE_SETTLE, while its schedule registers and state tables take in the
    state). Slots
    hold (token, round) or None.
    """

    def __init__(self, latency: int, rounds: int, settle: int = STATE_SETTLE,
                 credits: int = OUTPUT_CREDITS):
        for name, value in (("latency", latency), ("rounds", rounds), ("credits", credits)):
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive int, not {value!r}")
        if not isinstance(settle, int) or settle < 0:
            raise ValueError(f"settle must be an int >= 0, not {settle!r}")
        self.latency = latency
        self.rounds = rounds
        self.settle = settle
        self.credits = credits
        self.slots: list = [None] * latency
        self.count = 0          # pixels taken and not yet out of o
        self.fifo: list = []    # the FIFO's memory words, oldest first
        self.out = None         # the output register's token, None when empty

    def busy(self) -> bool:
        """``i.ready`` is low: stage 1 holds a pixel with rounds left, the schedule is
        still settling, or ``credits`` pixels are in the stage."""
        head = self.slots[0]
        return (self.settle > 0 or (head is not None and head[1] < self.rounds - 1)
                or self.count >= self.credits)

    def outputs(self, out_ready: bool) -> tuple[bool, object, bool]:
        """(o.valid, token at the output, i.ready) during the current clock."""
        return self.out is not None, self.out, not self.busy()

    def clock(self, in_valid: bool, in_token, out_ready: bool) -> bool:
        """Advance one clock edge; returns whether the input was accepted."""
        out_ready = bool(out_ready)
        _, _, ready = self.outputs(out_ready)
        accepted = ready and bool(in_valid)
        popped = self.out is not None and out_ready
        tail = self.slots[-1]
        write = tail is not None and tail[1] == self.rounds - 1
        if write and len(self.fifo) >= self.credits:
            raise AssertionError("the output FIFO overflowed: the credit rule is broken")
        # the read ahead takes a word written at an earlier edge
        if self.fifo and (self.out is None or out_ready):
            self.out = self.fifo.pop(0)
        elif out_ready:
            self.out = None
        if write:
            self.fifo.append(tail[0])
        self.count += int(accepted) - int(popped)
        head0 = self.slots[0]
        if self.settle == 0 and head0 is not None and head0[1] < self.rounds - 1:
            head = (head0[0], head0[1] + 1)
        else:
            head = (in_token, 0) if accepted else None
        if self.settle > 0:
            self.settle -= 1
        self.slots = [head, *self.slots[:-1]]
        return accepted


# ---------------------------------------------------------------------------------------
# Test scenes and inputs

def random_scene(rng: np.random.Generator, *, n_lights: int = 8, n_spots: int = 2,
                 n_directional: int = 2, lighting: str = "directphong",
                 bright: bool = False):
    """A Scene for tests and :func:`accuracy`: 8 random materials (shininess 0, 1 to 128,
    and 128), ``n_lights`` lights within 300 units of the origin (the camera eye), of
    which ``n_directional`` directional and ``n_spots`` spot lights (cutoff 10 to 90
    degrees, exponent 0 or 1 to 128), attenuation k0 in [0.75, 4] so that att <= 4/3.
    ``bright`` lights and materials saturate the outputs."""
    from model.scene import Camera, Light, Material, Scene

    def colour(lo=0.0, hi=1.0):
        return rng.uniform(lo, hi, 3)

    mats = {}
    for i in range(MATERIALS):
        shin = [0.0, 128.0][i] if i < 2 else float(rng.uniform(1, 128))
        mats[f"m{i}"] = Material(
            emission=colour(0, 0.3 if not bright else 1.9), ambient=colour(0, 0.5),
            diffuse=colour(0.2, 1.0), specular=colour(0, 1.0) if i != 3 else np.zeros(3),
            shininess=shin, reflectivity=float(rng.uniform()),
            environment="env" if i % 2 else None, texture="tex" if i % 3 else None)
    lights = []
    for i in range(n_lights):
        spot = i < n_spots
        direc = n_spots <= i < n_spots + n_directional
        pos = rng.normal(size=3)
        pos = pos / np.linalg.norm(pos) * rng.uniform(1, 300)
        k0 = 1.0 if rng.random() < 0.5 else float(rng.uniform(0.75, 4))
        att = (k0, float(rng.choice([0, rng.uniform(0, 0.05)])),
               float(rng.choice([0, rng.uniform(0, 1e-3)])))
        lights.append(Light(
            position=np.array([*pos, 0.0 if direc else 1.0]),
            ambient=colour(0, 0.2), diffuse=colour(0.3, 1.0 if not bright else 1.9),
            specular=colour(0, 1.0 if not bright else 1.9), attenuation=att,
            spot_direction=-pos / np.linalg.norm(pos) + rng.normal(0, 0.2, 3),
            spot_cutoff_deg=float(rng.uniform(10, 90)) if spot else 180.0,
            spot_exponent=float(rng.choice([0.0, rng.uniform(1, 128)]))))
    cam = Camera(eye=np.zeros(3), target=np.array([0.0, 0.0, -1.0]), up=np.array([0, 1.0, 0]))
    return Scene(camera=cam, width=64, height=64, meshes=[], materials=mats, lights=lights,
                 global_ambient=colour(0, 0.3), lighting=lighting)


def _light_dirs(state: dict, P: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """For each fragment, the float direction to one random enabled light (or random)."""
    lt = state["lights"]
    enabled = np.nonzero(lt["enabled"])[0]
    n = P.shape[0]
    d = rng.normal(size=(n, 3))
    if enabled.size:
        pick = enabled[rng.integers(0, enabled.size, n)]
        pos = lt["position"][pick].astype(np.float64)
        local = lt["directional"][pick] == 0
        d = np.where(local[:, None], pos - P, pos)
    return _unit_f(d + 1e-9)


def random_inputs(p: LightingParams, rng: np.random.Generator, n: int,
                  state: dict | None = None) -> dict:
    """Fragments in a box of +-100 units around the origin (POSITION codes), N' random
    (lengths 0.6 to 1.4) and half the time turned towards a light; R (at the ReflectedRay
    mantissa scale, 2**15 to 2**16) half the time within a few degrees of a light's
    direction (highlights), else random; random materials and cube colours. ``state``
    (default: that of ``random_scene(default_rng(0))``) places the lights."""
    if state is None:
        state = lighting_state(random_scene(np.random.default_rng(0)), 1.0)
    P = rng.uniform(-100, 100, (n, 3)) * (1 << POSITION.frac)
    P = np.round(P).astype(np.int64)
    ld = _light_dirs(state, P.astype(np.float64), rng)
    nv = _unit_f(rng.normal(size=(n, 3)))
    towards = rng.random(n) < 0.5
    nv = np.where(towards[:, None], _unit_f(ld + rng.normal(0, 0.5, (n, 3))), nv)
    nv = nv * rng.uniform(0.6, 1.4, (n, 1))
    N = np.clip(np.round(nv * (1 << VECTOR.frac)), VECTOR.min_code, VECTOR.max_code)
    rv = np.where((rng.random(n) < 0.5)[:, None],
                  _unit_f(ld + rng.normal(0, 0.03, (n, 3)) * rng.random((n, 1))),
                  _unit_f(rng.normal(size=(n, 3))))
    R = np.round(rv * rng.uniform(1 << 15, 1 << 16, (n, 1))).astype(np.int64)
    out = {}
    for j, a in enumerate("xyz"):
        out[f"n{a}"] = N[:, j].astype(np.int64)
        out[f"r{a}"] = R[:, j]
        out[f"p{a}"] = P[:, j]
    out["material"] = rng.integers(0, MATERIALS, n)
    for k in ("dr", "dg", "db", "sr", "sg", "sb"):
        out[k] = rng.integers(0, 256, n)
    return out


def edge_inputs(p: LightingParams, state: dict | None = None) -> dict:
    """Per enabled light: the fragment at the light itself (L = 0); N' towards the light
    and exactly away from it ("behind"); R exactly along L^ (x = 1, the highlight's
    peak); for spot lights, fragments on the cone's axis and just inside and outside
    its edge. Plus zero N', zero R, the most negative and largest codes, every
    material, and the cube colours 0 and 255."""
    if state is None:
        state = lighting_state(random_scene(np.random.default_rng(0)), 1.0)
    lt = state["lights"]
    rows = []
    one = 1 << VECTOR.frac

    def add(P, N, R, mat=0, d=(255, 0, 128), s=(0, 255, 1)):
        rows.append([*N, *R, *P, mat, *d, *s])

    base_p = np.array([0, 0, -20 << POSITION.frac])
    for rec in np.nonzero(lt["enabled"])[0]:
        pos = lt["position"][rec]
        if lt["directional"][rec]:
            P = base_p
            L = pos.astype(np.float64)
        else:
            P = np.clip(pos - np.array([300, -200, 500]), POSITION.min_code, POSITION.max_code)
            L = (pos - P).astype(np.float64)
            add(pos, (one, 0, 0), (1 << 16, 0, 0), mat=rec % MATERIALS)  # L = 0
        u = L / np.linalg.norm(L)
        N = np.round(u * one).astype(np.int64)
        R = np.round(u * (1 << 16)).astype(np.int64)
        for mat in range(MATERIALS):
            add(P, N, R, mat)          # facing the light, R on L^
            add(P, -N, R, mat)         # light exactly behind
        add(P, N, -R, 1)
        if lt["spot"][rec] and not lt["directional"][rec]:
            S = lt["spot_direction"][rec] / float(one)
            cos_c = lt["spot_cos_cutoff"][rec] * COS.ulp
            ang = np.arccos(np.clip(cos_c, -1, 1))
            perp = np.cross(S, [0.3, 0.5, 0.8])
            perp /= np.linalg.norm(perp)
            for delta in (-1e-3, -1e-5, 0.0, 1e-5, 1e-3, -ang):
                a = ang + delta
                dirv = np.cos(a) * S + np.sin(a) * perp  # from the light to P: c = cos a
                Pc = np.round(lt["position"][rec] + dirv * (80 << POSITION.frac))
                Pc = np.clip(Pc, POSITION.min_code, POSITION.max_code).astype(np.int64)
                Lc = (lt["position"][rec] - Pc).astype(np.float64)
                uc = Lc / np.linalg.norm(Lc)
                add(Pc, np.round(uc * one).astype(np.int64),
                    np.round(uc * (1 << 16)).astype(np.int64), 2)
    mn, mx = VECTOR.min_code, VECTOR.max_code
    for mat in range(MATERIALS):
        add(base_p, (0, 0, 0), (0, 0, 1 << 16), mat)
        add(base_p, (0, one, 0), (0, 0, 0), mat)
        add(base_p, (mn, mn, mn), (1 << 16, -(1 << 16), 1 << 16), mat, (0, 0, 0), (255, 255, 255))
        add(base_p, (mx, mx, mx), (-(1 << 16), 1 << 16, 1 << 16), mat, (255, 255, 255),
            (0, 0, 0))
    add((POSITION.max_code,) * 3, (one, one, one), (1 << 16, 1 << 16, 1 << 16), 4)
    add((POSITION.min_code,) * 3, (-one, -one, -one), (RAY_MANT.min_code, 0, RAY_MANT.max_code), 5)
    cols = np.array(rows, dtype=np.int64)
    return {k: cols[:, j].copy() for j, k in enumerate(INPUT_FIELDS)}


def _errors(p: LightingParams, inputs: dict, state: dict) -> dict:
    out = lighting_model(p, inputs, state)
    ref = lighting_reference(p, inputs, state)
    got_b = np.stack([out[f"base_{c}"] for c in "rgb"], -1) * COLOR.ulp
    got_s = np.stack([out[f"spec_{c}"] for c in "rgb"], -1) * COLOR.ulp
    eb = np.abs(got_b - ref["base"]).max(axis=1) / COLOR.ulp
    es = np.abs(got_s - ref["spec"]).max(axis=1) / COLOR.ulp
    return {"base": eb, "spec": es, "ref": ref}


#: Distance to a discontinuity (spot cone edge, terminator N^.L^ = 0) within which a
#: fragment is not counted in :func:`accuracy`: the float64 decision may go either way.
DISCONTINUITY_MARGIN = 2.0 ** -11


def accuracy(p: LightingParams | None = None, scenes: int = 12, n: int = 20_000,
             seed: int = 3) -> dict:
    """Error of the model against the float64 lighting equation, in COLOR ulps (2**-11)
    of base and spec, over ``scenes`` random scenes (``random_scene``: 8 lights, 2 spot
    and 2 directional) of ``n`` fragments each (``random_inputs``) plus their edge
    inputs, and the same for reflectance mode. Fragments within
    ``DISCONTINUITY_MARGIN`` of a spot cone's edge or of a terminator are counted apart
    (``discontinuity_fragments``)."""
    p = p or LightingParams()
    rng = np.random.default_rng(seed)
    errs, worst = [], (-1.0, None, None)
    by_n = {"0": 0.0, "1-16": 0.0, "16-64": 0.0, "64-128": 0.0}
    near = 0
    total = 0
    for k in range(scenes):
        st = lighting_state(random_scene(rng, n_spots=2 + k % 3), 1.0,
                            light_channels=p.light_channels)
        rnd, edg = random_inputs(p, rng, n, st), edge_inputs(p, st)
        inp = {key: np.concatenate([rnd[key], edg[key]]) for key in INPUT_FIELDS}
        e = _errors(p, inp, st)
        ref = e["ref"]
        keep = (ref["cone_margin"] > DISCONTINUITY_MARGIN) & (
            ref["terminator_margin"] > DISCONTINUITY_MARGIN)
        near += int((~keep).sum())
        total += keep.size
        both = np.maximum(e["base"], e["spec"])[keep]
        errs.append(np.stack([e["base"][keep], e["spec"][keep]], -1))
        j = int(np.argmax(both))
        if both[j] > worst[0]:
            idx = np.nonzero(keep)[0][j]
            worst = (float(both[j]), {kk: int(a[idx]) for kk, a in inp.items()}, k)
        shin = st["materials"]["shininess"][inp["material"]][keep] * PHONG_N.ulp
        for name, lo, hi in (("0", -1, 0), ("1-16", 0, 16), ("16-64", 16, 64),
                             ("64-128", 64, 129)):
            sel = (shin > lo) & (shin <= hi)
            if sel.any():
                by_n[name] = max(by_n[name], float(e["spec"][keep][sel].max()))
    err = np.concatenate(errs)
    # reflectance mode
    st = lighting_state(random_scene(rng, lighting="reflectance"), 1.0)
    inp = random_inputs(p, rng, n, st)
    er = _errors(p, inp, st)
    refl = np.maximum(er["base"], er["spec"])
    fmt = {k: str(f) for k, f in INPUT_FORMATS.items()}
    fmt.update(dict.fromkeys(OUTPUT_FIELDS, str(COLOR)))
    return {
        "unit": "lighting",
        "formats": fmt,
        "inputs": int(err.shape[0]),
        "domain": (f"directphong: {scenes} random scenes (8 lights: 2-4 spot, 2 directional; "
                   f"att <= 4/3; shininess 0, 1-128, 128) x ({n} random fragments + edge "
                   "fragments), fragments near a discontinuity excluded"),
        "max_err_ulp": float(err.max()),
        "mean_err_ulp": float(err.mean()),
        "max_abs_err": float(err.max() * COLOR.ulp),
        "mean_abs_err": float(err.mean() * COLOR.ulp),
        "worst_input": worst[1],
        "worst_scene": worst[2],
        "max_err_ulp_base": float(err[:, 0].max()),
        "max_err_ulp_spec": float(err[:, 1].max()),
        "mean_err_ulp_base": float(err[:, 0].mean()),
        "mean_err_ulp_spec": float(err[:, 1].mean()),
        "max_err_ulp_spec_by_shininess": by_n,
        "share_within_1_ulp": float(np.mean(err.max(axis=1) <= 1.0)),
        "discontinuity_fragments": near,
        "fragments_total": total,
        "reflectance_max_err_ulp": float(refl.max()),
        "reflectance_mean_err_ulp": float(refl.mean()),
        "light_channels": p.light_channels,
        "rom_bits": p.rom_bits,
        "multipliers": {"shared": p.shared_multipliers,
                        "per_channel": p.channel_multipliers, "total": p.multiplier_count},
    }
