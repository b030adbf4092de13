"""Perspective correction ("homogeneous" interpolation): golden model and float64 reference.

Contract (shared with ``hdl/perspective.py``)
---------------------------------------------
Input: one rasterizer fragment (``model/rasterizer.py``): ``x``, ``y`` (PIXEL); ``q`` and
the 17 attribute planes ``depth, u, v, s, t, nx, ny, nz, ex, ey, ez, px, py, pz, cr, cg,
cb``, each the top F = ``frag_bits`` (32) bits of its accumulator, signed: q is
q_hat * 2**(F-2) (q_hat in (0, 1], per triangle), a plane is V_norm * 2**(F-2) with
V_norm = V q_hat / R (homogeneous mode) or V / R (linear mode), R = 2**int_bits of the
attribute's WC format (``rasterizer.PLANE_FORMAT``); the bump matrix ``a00..a21`` and
``material`` pass through.
Per-frame state: one bit per attribute of ``scene.ATTRIBUTES`` (texcoord -> u, v;
bumpcoord -> s, t; normal -> n*; eye -> e*; light -> p*; color -> c*; depth), 1 =
homogeneous (``perspective_state``).

Output: the WC fragment: x, y, depth (DEPTH), u, v, s, t (TEXCOORD), nx..ez (VECTOR),
px..pz (POSITION), cr, cg, cb (COLOR), a00..a21, material, and ``persp_clamped``.
A value V of a format with w bits (s = 1 if signed) is the code V_norm * 2**(w - s).

Algorithm (M = F - 1 magnitude bits of q; Wr = reciprocal input bits, 24; the divider's
mantissa has Fr = 17 fraction bits; one 18-bit signed operand per product)
1. Qc = max(q, 0); lz = leading zeros of Qc in M bits. Every homogeneous plane is first
   clamped to [-Qc, Qc] (|V_norm| <= 1; a clamp sets the flag), then *both* Qc and the
   plane are shifted left by the same lz: this is the normalisation that keeps the
   precision of A = (A q) / q constant from the near to the far plane (the paper's
   "extra precision bits": q of a far pixel has lz leading zeros, and so has A q).
   Qn = Qc << lz is in [2**(M-1), 2**M); |AQn| <= Qn.
2. Qr = Qn >> (M - Wr), the reciprocal's input in [2**(Wr-1), 2**Wr):
   1/Qr ~= mant * 2**-(Fr + shift), mant in [1, 2) as UQ1.17, shift in {Wr-1, Wr}
   (``model/reciprocal.py``: faithful, relative error < 2**-17).
3. aqn = round_shift(AQn, M - 17), saturated to [-2**17, 2**17 - 1] (18-bit signed:
   the only case that saturates is AQn within half an LSB of +Qn ~ 2**M).
4. A = round_shift(aqn * mant, 17 + Fr + shift - Wr - (w - s)), because
   V_norm = AQn / Qn ~= aqn 2**(Wr-17) / Qr; then saturated to the format (flag).
   q <= 0 has no reciprocal: every homogeneous plane is 0 and the flag is set.
Linear planes: A = round_shift(plane, F - 2 - (w - s)), saturated (flag).
Rounding is round_shift (to nearest, ties away from zero) everywhere.

Error against the exact A = V (measured by ``accuracy`` end to end, from the setup's
float64 vertex data through the rasterizer; the unit itself against exact division of
its input codes in ``unit_accuracy``): the 18-bit aqn carries V_norm with an LSB of
2**(M-17) / Qn in (2**-17, 2**-16], the reciprocal adds a relative error < 2**-17, the
product rounds once more. So an 18-bit format (TEXCOORD, POSITION) is within about
2 ulps, VECTOR (16) within 1, COLOR (12) within 0.5 (+ rounding). DEPTH has 24 bits:
in homogeneous mode (a w-buffer) it is limited by the same 17-bit products to about
2**-17, i.e. some 2**7 DEPTH ulps; in linear mode (a z-buffer, exact plane) it is
within an ulp. See ``accuracy()`` for the measured figures.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from model.formats import (
    BUMP_MATRIX,
    DSP_OPERAND_BITS,
    PIXEL,
    PLANE_ACC_BITS,
    PLANE_FRAG_BITS,
    RECIP_IN,
    RECIP_MANT,
    Fixed,
    check_width,
    leading_zeros,
    round_shift,
    round_shift_by,
    saturate,
)
from model.rasterizer import MATRIX_FIELDS, PLANE_ATTRIBUTE, PLANE_FORMAT, PLANES
from model.reciprocal import ReciprocalParams, reciprocal_unchecked
from model.scene import ATTRIBUTES

__all__ = [
    "ATTR_PLANES",
    "OUTPUT_FIELDS",
    "PerspectiveParams",
    "accuracy",
    "edge_inputs",
    "perspective_model",
    "perspective_reference",
    "perspective_state",
    "random_inputs",
    "unit_accuracy",
]

#: The attribute planes (every plane but q), in output order.
ATTR_PLANES = PLANES[1:]
#: Output fields in layout order.
OUTPUT_FIELDS = ("x", "y", *ATTR_PLANES, *MATRIX_FIELDS, "material", "persp_clamped")
#: Bits of the multiplier operand carrying (A q) after normalisation.
AQ_BITS = DSP_OPERAND_BITS


@dataclass(frozen=True)
class PerspectiveParams:
    """Widths of the perspective unit (all validated on construction).

    frag_bits : F, bits of q and of every plane on input, in [26, 48] (the rasterizer's
        ``frag_bits``, default ``PLANE_FRAG_BITS`` = 32; DEPTH's 24 bits plus the sign and
        headroom bits need 26).
    pixel_bits, matrix_bits, material_bits : pass-through widths (12, 16, 3).
    recip_width : Wr, bits of the reciprocal's input, in [18, F - 1].
    recip_frac, recip_index_bits, recip_guard_bits : the divider's (17, 9, 5); see
        ``model/reciprocal.py``. recip_frac must be >= 9 so that DEPTH's shift is >= 1.
    """

    frag_bits: int = PLANE_FRAG_BITS
    pixel_bits: int = PIXEL.width
    matrix_bits: int = BUMP_MATRIX.width
    material_bits: int = 3
    recip_width: int = RECIP_IN.width
    recip_frac: int = RECIP_MANT.frac
    recip_index_bits: int = 9
    recip_guard_bits: int = 5

    def __post_init__(self):
        check_width("frag_bits", self.frag_bits, lo=26, hi=48)
        check_width("pixel_bits", self.pixel_bits, lo=2, hi=13)
        check_width("matrix_bits", self.matrix_bits, lo=2, hi=18)
        check_width("material_bits", self.material_bits, lo=1, hi=8)
        check_width("recip_width", self.recip_width, lo=18, hi=self.frag_bits - 1)
        check_width("recip_frac", self.recip_frac, lo=9, hi=DSP_OPERAND_BITS - 1)
        check_width("recip_index_bits", self.recip_index_bits, lo=1, hi=self.recip_width - 1)
        check_width("recip_guard_bits", self.recip_guard_bits, lo=2, hi=8)
        _ = self.recip  # the divider validates its own combination (DSP limit)

    @cached_property
    def recip(self) -> ReciprocalParams:
        return ReciprocalParams(width=self.recip_width, out_frac=self.recip_frac,
                                index_bits=self.recip_index_bits,
                                guard_bits=self.recip_guard_bits)

    @property
    def mag_bits(self) -> int:  # M
        return self.frag_bits - 1

    @property
    def plane_format(self) -> Fixed:
        return Fixed(self.frag_bits, self.frag_bits - 2, True)

    @property
    def input_formats(self) -> dict[str, Fixed]:
        f = {"x": Fixed(self.pixel_bits, 0, False), "y": Fixed(self.pixel_bits, 0, False)}
        f.update({pl: self.plane_format for pl in PLANES})
        f.update({a: Fixed(self.matrix_bits, self.matrix_bits - 2, True)
                  for a in MATRIX_FIELDS})
        f["material"] = Fixed(self.material_bits, 0, False)
        return f

    @property
    def output_formats(self) -> dict[str, Fixed]:
        f = {"x": Fixed(self.pixel_bits, 0, False), "y": Fixed(self.pixel_bits, 0, False)}
        f.update(PLANE_FORMAT)
        f.update({a: Fixed(self.matrix_bits, self.matrix_bits - 2, True)
                  for a in MATRIX_FIELDS})
        f["material"] = Fixed(self.material_bits, 0, False)
        f["persp_clamped"] = Fixed(1, 0, False)
        return f

    def product_shift(self, plane: str) -> int:
        """Right shift of aqn * mant when the reciprocal's shift is Wr (one less for Wr-1)."""
        fmt = PLANE_FORMAT[plane]
        return AQ_BITS - 1 + self.recip_frac - (fmt.width - fmt.signed)

    def linear_shift(self, plane: str) -> int:
        fmt = PLANE_FORMAT[plane]
        return self.frag_bits - 2 - (fmt.width - fmt.signed)

    @property
    def multipliers(self) -> list[str]:
        return [f"{AQ_BITS}x{self.recip_frac + 1} signed x unsigned (A q) * (1/q), "
                f"x{len(ATTR_PLANES)}",
                f"{self.recip.c1_bits}x{self.recip.dx_bits} unsigned (reciprocal)"]


def perspective_state(scene) -> dict:
    """Per-frame state from a Scene: 1 for every homogeneous attribute."""
    return {a: int(scene.interpolation.get(a, "homogeneous") == "homogeneous")
            for a in ATTRIBUTES}


def perspective_checked_state(state) -> dict:
    """The state as ``perspective_unchecked`` takes it (checked; None: all homogeneous)."""
    return _state(state)


def _state(state) -> dict:
    state = dict.fromkeys(ATTRIBUTES, 1) if state is None else state
    out = {}
    for a in ATTRIBUTES:
        if a not in state:
            raise ValueError(f"perspective state lacks attribute {a!r}")
        v = int(state[a])
        if v not in (0, 1):
            raise ValueError(f"perspective state {a!r} must be 0 (linear) or 1 "
                             f"(homogeneous), not {state[a]!r}")
        out[a] = v
    return out


def _leading_zeros(v: np.ndarray, width: int) -> np.ndarray:
    return leading_zeros(v, width)


def _normalise(p: PerspectiveParams, q: np.ndarray):
    """(Qc, lz, zero, mant, shift) of the shared q path."""
    M, Wr = p.mag_bits, p.recip_width
    qc = np.maximum(q, 0)
    zero = qc == 0
    lz = _leading_zeros(qc, M)
    qn = qc << lz  # q <= 0: 0 << M is 0
    rec = reciprocal_unchecked(p.recip, qn >> (M - Wr))
    return qc, lz, zero, rec["mant"], rec["shift"]


def perspective_model(p: PerspectiveParams, inputs: dict, state: dict | None = None, *,
                      shared_shift: bool = True) -> dict:
    """Bit-exact WC fragments (dict of int64 arrays) from rasterizer fragments.

    ``shared_shift=False`` is an ablation for ``accuracy`` only (not the hardware): the
    planes are cut to 18 bits *without* q's normalising shift (the divider still
    normalises q itself), which is what the shared shift saves at the far plane."""
    modes = _state(state)
    ins = {k: fmt.check_codes(np.asarray(inputs[k], dtype=np.int64), k)
           for k, fmt in p.input_formats.items()}
    return perspective_unchecked(p, ins, modes, shared_shift=shared_shift)


def perspective_unchecked(p: PerspectiveParams, ins: dict, modes: dict, *,
                          shared_shift: bool = True, flags: bool = True,
                          planes=None) -> dict:
    """perspective_model of int64 inputs already known to be in range, and of the
    checked state (``_state``). ``flags=False`` leaves out ``persp_clamped`` (for a
    caller that does not read it). ``planes``: only these attribute planes (each is
    made from q and its own plane alone), and x, y: the inputs need only those."""
    M, Wr = p.mag_bits, p.recip_width
    qc, lz, zero, mant, shift = _normalise(p, ins["q"])
    out = {"x": ins["x"], "y": ins["y"]}
    homogeneous = [pl for pl in ATTR_PLANES if modes[PLANE_ATTRIBUTE[pl]]]
    # q <= 0 flags every homogeneous attribute (and gives it 0: below)
    clamped = zero.copy() if homogeneous else np.zeros(qc.shape, dtype=bool)
    if not flags:
        clamped = None
    nqc = -qc
    drop = M - (AQ_BITS - 1)
    k_of = {}  # product shift -> the per-fragment shift (1 where q <= 0), 2**shift
    for pl in ATTR_PLANES if planes is None else planes:
        fmt = PLANE_FORMAT[pl]
        aq = ins[pl]
        if pl in homogeneous:
            aqc = np.minimum(np.maximum(aq, nqc), qc)
            # q <= 0: aqc is 0, so everything below is 0 without masking
            aqn = aqc << lz
            if shared_shift:
                # |aqn| <= qc << lz < 2**M, so the rounded value is in [-2**17, 2**17]:
                # of the clip to 18 bits signed only the top end can act
                a18 = np.minimum(round_shift(aqn, drop), (1 << (AQ_BITS - 1)) - 1)
            else:  # keep 18 bits at q's *unshifted* scale, then realign
                aqn = round_shift(aqc, drop) << drop
                aqn = aqn << lz
                a18 = np.clip(round_shift(aqn, drop), -(1 << (AQ_BITS - 1)),
                              (1 << (AQ_BITS - 1)) - 1)
            ps = p.product_shift(pl)
            if ps not in k_of:
                k = np.where(zero, 1, shift + (ps - Wr))
                fits = k.size == 0 or (k.min() >= 0 and k.max() <= 62)
                k_of[ps] = (k, (1 << k) if fits else None)
            k, pow2 = k_of[ps]
            val = (round_shift(a18 * mant, k) if pow2 is None
                   else round_shift_by(a18 * mant, k, pow2))
            sat = np.minimum(np.maximum(val, fmt.min_code), fmt.max_code)  # np.clip
            if flags:
                clamped |= sat != val  # saturate's flag
                clamped |= aqc != aq
            val = sat
        else:
            val, over = saturate(round_shift(aq, p.linear_shift(pl)), fmt)
            if flags:
                clamped |= over
        out[pl] = val
    if planes is not None:
        return out
    for c in (*MATRIX_FIELDS, "material"):
        out[c] = ins[c]
    if not flags:
        return {k: np.asarray(out[k], dtype=np.int64) for k in OUTPUT_FIELDS[:-1]}
    out["persp_clamped"] = clamped.astype(np.int64)
    return {k: np.asarray(out[k], dtype=np.int64) for k in OUTPUT_FIELDS}


def perspective_reference(p: PerspectiveParams, inputs: dict,
                          state: dict | None = None) -> dict:
    """The ideal result of the input codes in float64, in output code units (before
    saturation): homogeneous planes (plane / q) * 2**(w - s), linear ones
    plane * 2**(w - s - (F - 2)). q <= 0 gives 0 for homogeneous planes."""
    modes = _state(state)
    q = np.asarray(inputs["q"], dtype=np.float64)
    out = {}
    for pl in ATTR_PLANES:
        fmt = PLANE_FORMAT[pl]
        aq = np.asarray(inputs[pl], dtype=np.float64)
        scale = 2.0 ** (fmt.width - fmt.signed)
        if modes[PLANE_ATTRIBUTE[pl]]:
            with np.errstate(divide="ignore", invalid="ignore"):
                out[pl] = np.where(q > 0, np.clip(aq / np.where(q > 0, q, 1), -1, 1), 0) * scale
        else:
            out[pl] = aq * scale * 2.0 ** -(p.frag_bits - 2)
    return out


def random_inputs(p: PerspectiveParams, rng: np.random.Generator, n: int) -> dict:
    """Random fragments: q log-uniform over every binade of its M bits (so every lz),
    each plane V_norm * q (+- a few LSBs of noise) with V_norm uniform in the format's
    range, a few percent out of range; random pass-through fields."""
    M = p.mag_bits
    binade = rng.integers(0, M - 1, n)
    q = (np.int64(1) << binade) | (rng.integers(0, 1 << 62, n) & ((np.int64(1) << binade) - 1))
    out = {"x": rng.integers(0, 1 << p.pixel_bits, n), "y": rng.integers(0, 1 << p.pixel_bits, n),
           "q": q}
    pf = p.plane_format
    for pl in ATTR_PLANES:
        fmt = PLANE_FORMAT[pl]
        v = rng.uniform(-1.0 if fmt.signed else 0.0, 1.0, n)
        v = np.where(rng.random(n) < 0.03, rng.uniform(-1.2, 1.2, n), v)
        aq = np.floor(v * q.astype(np.float64) + 0.5).astype(np.int64)
        aq = aq + rng.integers(-3, 4, n)
        out[pl] = np.clip(aq, pf.min_code, pf.max_code)
    for a in MATRIX_FIELDS:
        out[a] = rng.integers(-(1 << (p.matrix_bits - 1)), 1 << (p.matrix_bits - 1), n)
    out["material"] = rng.integers(0, 1 << p.material_bits, n)
    return out


def edge_inputs(p: PerspectiveParams) -> dict:
    """q = 0, negative, 1, all ones, every power of two; planes at 0, +-q, +-(q + 1),
    the extremes of the input format, rounding ties of the 18-bit operand."""
    M = p.mag_bits
    pf = p.plane_format
    qs = [0, -1, pf.min_code, 1, 2, 3, (1 << M) - 1, (1 << (M - 1)), (1 << (M - 1)) - 1]
    qs += [1 << k for k in range(M)]
    rows = []
    for q in qs:
        qc = max(q, 0)
        half = 1 << (M - AQ_BITS) if M > AQ_BITS else 0
        for aq in (0, qc, -qc, qc + 1, -qc - 1, pf.max_code, pf.min_code, qc // 2, -qc // 3,
                   half, -half, 3 * half):
            rows.append((q, int(np.clip(aq, pf.min_code, pf.max_code))))
    n = len(rows)
    arr = np.array(rows, dtype=np.int64)
    out = {"x": np.arange(n) % (1 << p.pixel_bits), "y": (np.arange(n) * 7) % (1 << p.pixel_bits),
           "q": arr[:, 0]}
    for i, pl in enumerate(ATTR_PLANES):
        # rotate the plane values between fields so each field sees every case
        out[pl] = np.roll(arr[:, 1], i)
    mx = 1 << (p.matrix_bits - 1)
    for i, a in enumerate(MATRIX_FIELDS):
        out[a] = np.array([(-mx, mx - 1, 0, 1, -1)[(k + i) % 5] for k in range(n)])
    out["material"] = np.arange(n) % (1 << p.material_bits)
    return out


def _ulp_errors(p, got: dict, exact: dict) -> dict:
    """|code - clamp(exact)| per attribute plane, exact in output code units."""
    errs = {}
    for pl in ATTR_PLANES:
        fmt = PLANE_FORMAT[pl]
        errs[pl] = np.abs(got[pl] - np.clip(exact[pl], fmt.min_code, fmt.max_code))
    return errs


def unit_accuracy(p: PerspectiveParams | None = None, n: int = 200_000,
                  state: dict | None = None) -> dict:
    """The unit alone: model against exact division of its own input codes."""
    p = p or PerspectiveParams()
    inputs = random_inputs(p, np.random.default_rng(11), n)
    got = perspective_model(p, inputs, state)
    errs = _ulp_errors(p, got, perspective_reference(p, inputs, state))
    return {pl: float(e.max()) for pl, e in errs.items()}


def sweep_scenes(rng: np.random.Generator, n_scenes: int, width: int = 96, height: int = 72):
    """Random scenes through setup: camera at the origin, near/far ratios up to 2**16;
    ground planes and walls from near to far, random triangles at every depth."""
    from model.scene import Camera, Material, Mesh, Scene

    scenes = []
    for k in range(n_scenes):
        near = float(2.0 ** rng.uniform(-6, 0))
        far = near * float(2.0 ** (16 if k == 0 else rng.uniform(4, 16)))
        tris = []
        for _ in range(3):   # big planes from the near plane to the far plane
            h = rng.uniform(0.2, 2.0) * near * 4 * rng.choice([-1, 1])
            x0, x1 = sorted(rng.uniform(-far, far, 2))
            z0, z1 = -near * 0.5, -far * 1.1
            quad = [[x0, h, z0], [x1, h, z0], [x1, h, z1], [x0, h, z1]]
            if rng.random() < 0.5:  # a wall instead of a floor
                quad = [[v[1], v[0] * 0.2, v[2]] for v in quad]
            tris += [[quad[0], quad[1], quad[2]], [quad[0], quad[2], quad[3]]]
        for _ in range(40):  # random triangles at log-uniform depth
            z = -near * float(2.0 ** rng.uniform(0, np.log2(far / near)))
            c = np.array([rng.uniform(-1, 1) * -z * 0.6, rng.uniform(-1, 1) * -z * 0.45, z])
            tris.append(list(c + rng.normal(0, 1, (3, 3)) * -z * rng.uniform(0.02, 0.5)))
        pos = np.array(tris, dtype=np.float64)
        T = len(tris)
        nrm = rng.normal(0, 1, (T, 3, 3))
        tex = rng.uniform(-6, 6, (T, 3, 2)) + rng.uniform(-100, 100, (T, 1, 2))
        mesh = Mesh(positions=pos, normals=nrm, texcoords=tex,
                    bumpcoords=rng.uniform(-7, 7, (T, 3, 2)),
                    tangents=rng.normal(0, 0.5, (T, 3, 2)), colors=rng.uniform(0, 1, (T, 3, 3)),
                    material="m")
        cam = Camera(eye=np.zeros(3), target=np.array([0.0, 0.0, -1.0]),
                     up=np.array([0.0, 1.0, 0.0]), fov_y_deg=float(rng.uniform(30, 90)),
                     near=near, far=far)
        scenes.append(Scene(camera=cam, width=width, height=height, meshes=[mesh],
                            materials={"m": Material(bump_amplitude=0.5)}, lights=[],
                            source=f"<sweep {k}>"))
    return scenes


def _sweep(p: PerspectiveParams, mode: str, n_scenes: int, seed: int,
           size: tuple[int, int] = (96, 72)):
    from model.rasterizer import RasterizerParams, rasterize
    from model.setup import plane_values, setup_frame

    # the rasterizer at the defaults' guard bits, A - F (the model's int64 holds A <= 48)
    acc_bits = min(48, p.frag_bits + PLANE_ACC_BITS - PLANE_FRAG_BITS)
    rp = RasterizerParams(acc_bits=acc_bits, frag_bits=p.frag_bits, pixel_bits=p.pixel_bits,
                          matrix_bits=p.matrix_bits, material_bits=p.material_bits)
    rng = np.random.default_rng(seed)
    errs = {pl: [] for pl in ATTR_PLANES}
    worst: dict = {}
    count = flagged = 0
    ratios = []
    for scene in sweep_scenes(rng, n_scenes, *size):
        scene.interpolation = {a: mode for a in ATTRIBUTES}
        fs = setup_frame(scene, rp)
        frags, tri = rasterize(rp, fs.records, fs.state)
        if tri.size == 0:
            continue
        out = perspective_model(p, frags, perspective_state(scene))
        exact = plane_values(fs, tri, frags["x"], frags["y"])
        if mode == "homogeneous":  # ablation: the 18-bit operand without the shared shift
            naive = perspective_model(p, frags, perspective_state(scene), shared_shift=False)
            for pl in ATTR_PLANES:
                fmt = PLANE_FORMAT[pl]
                e = np.abs(naive[pl] - np.clip(exact[pl] * 2.0 ** fmt.frac, fmt.min_code,
                                               fmt.max_code))
                worst["naive"] = max(worst.get("naive", 0.0), float(e.max())) \
                    if pl != "depth" else worst.get("naive", 0.0)
        count += tri.size
        flagged += int(out["persp_clamped"].sum())
        ratios.append(scene.camera.far / scene.camera.near)
        for pl in ATTR_PLANES:
            fmt = PLANE_FORMAT[pl]
            e = np.abs(out[pl] - np.clip(exact[pl] * 2.0 ** fmt.frac, fmt.min_code,
                                         fmt.max_code))
            errs[pl].append(e)
            i = int(np.argmax(e))
            key = "depth" if pl == "depth" else "err"
            if e[i] > worst.get(key, {"err": -1.0})["err"]:
                worst[key] = {"err": float(e[i]), "plane": pl,
                              "input": {k: int(frags[k][i]) for k in ("x", "y", "q", pl)},
                              "near_far": scene.camera.far / scene.camera.near}
    errs = {pl: np.concatenate(v) for pl, v in errs.items()}
    return errs, worst, count, flagged, ratios


def accuracy(p: PerspectiveParams | None = None, n_scenes: int = 12,
             size: tuple[int, int] = (96, 72)) -> dict:
    """End-to-end error of every WC field, in ulps of its format, against the exact
    perspective-correct (or linear) value from the setup's float64 vertex data, over a
    random scene sweep (near/far up to 2**16; setup -> rasterizer -> this unit; scenes
    of ``size`` pixels), with every attribute homogeneous (the default) and,
    separately, every one linear."""
    p = p or PerspectiveParams()
    errs, worst, count, flagged, ratios = _sweep(p, "homogeneous", n_scenes, 99, size)
    lin, _, lin_count, _, _ = _sweep(p, "linear", max(n_scenes // 3, 1), 98, size)
    no_depth = [pl for pl in ATTR_PLANES if pl != "depth"]
    allerr = np.concatenate([errs[pl] for pl in no_depth])
    return {
        "unit": "perspective",
        "formats": {"q, planes (in)": str(p.plane_format), **{pl: str(PLANE_FORMAT[pl])
                                                               for pl in ATTR_PLANES}},
        "inputs": int(count),
        "domain": f"{n_scenes} random scenes, near/far {min(ratios):.0f} .. {max(ratios):.0f} "
                  "(up to 2^16), ground planes and walls from near to far plus random "
                  f"triangles at every depth, {size[0]}x{size[1]}, every attribute "
                  "homogeneous",
        "max_err_ulp": float(allerr.max()),
        "mean_err_ulp": float(allerr.mean()),
        "max_abs_err": float(max(errs[pl].max() * PLANE_FORMAT[pl].ulp for pl in no_depth)),
        "mean_abs_err": float(np.mean([errs[pl].mean() * PLANE_FORMAT[pl].ulp
                                       for pl in no_depth])),
        "note": "max/mean_err_ulp exclude depth (see depth_* : a homogeneous w-buffer "
                "depth is limited to ~2^-17 by the 18-bit products, i.e. ~2^7 DEPTH ulps)",
        "worst_input": worst["err"]["input"],
        "worst": {k: v for k, v in worst["err"].items() if k != "input"},
        "depth_worst": worst["depth"],
        "max_err_ulp_without_shared_shift": worst.get("naive", 0.0),
        "max_err_ulp_by_field": {pl: float(errs[pl].max()) for pl in ATTR_PLANES},
        "mean_err_ulp_by_field": {pl: float(errs[pl].mean()) for pl in ATTR_PLANES},
        "depth_max_err_ulp": float(errs["depth"].max()),
        "depth_max_abs_err": float(errs["depth"].max() * PLANE_FORMAT["depth"].ulp),
        "clamped_fragments": int(flagged),
        "linear_mode": {"fragments": int(lin_count),
                        "max_err_ulp_by_field": {pl: float(lin[pl].max()) for pl in ATTR_PLANES}},
        "unit_vs_exact_division_max_err_ulp": unit_accuracy(p, 50_000),
        "multipliers": p.multipliers,
        "rom_bits": p.recip.rom_bits,
    }


def main(argv: list[str] | None = None) -> int:
    """``python -m model.perspective``: the end-to-end error against the plane width."""
    import argparse
    import time

    ap = argparse.ArgumentParser(
        prog="python -m model.perspective",
        description="End-to-end error of perspective correction (setup, rasterizer, this "
                    "unit; the accuracy() sweep) at each fragment plane width F, the "
                    "rasterizer's accumulators at F + "
                    f"{PLANE_ACC_BITS - PLANE_FRAG_BITS} bits.")
    ap.add_argument("--frag-bits", default=str(PLANE_FRAG_BITS),
                    help=f"F values, comma-separated, each in [26, 40] (default "
                         f"{PLANE_FRAG_BITS}, PLANE_FRAG_BITS)")
    ap.add_argument("--scenes", type=int, default=12, help="random scenes (default 12)")
    ap.add_argument("--size", default="512x384",
                    help="scene size WxH in pixels (default 512x384)")
    args = ap.parse_args(argv)
    try:
        widths = [int(f) for f in args.frag_bits.split(",")]
        w, h = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        ap.error(f"--frag-bits takes integers and --size WxH, not {args.frag_bits!r}, "
                 f"{args.size!r}")
    if any(not 26 <= f <= 48 - (PLANE_ACC_BITS - PLANE_FRAG_BITS) for f in widths):
        ap.error(f"--frag-bits: each in [26, {48 - (PLANE_ACC_BITS - PLANE_FRAG_BITS)}]")
    if args.scenes < 1 or not (8 <= w <= 4096 and 8 <= h <= 4096):
        ap.error("--scenes must be >= 1 and --size within 8x8 .. 4096x4096")
    print(f"{args.scenes} scenes of {w}x{h}; error in ulps of each field's format")
    print("F   A   max (no depth)  mean    depth max  linear max  seconds")
    for f in widths:
        t0 = time.monotonic()
        r = accuracy(PerspectiveParams(frag_bits=f), n_scenes=args.scenes, size=(w, h))
        lin = max(v for k, v in r["linear_mode"]["max_err_ulp_by_field"].items()
                  if k != "depth")
        print(f"{f:<3d} {f + PLANE_ACC_BITS - PLANE_FRAG_BITS:<3d} "
              f"{r['max_err_ulp']:<15.3f} {r['mean_err_ulp']:<7.4f} "
              f"{r['depth_max_err_ulp']:<10.2f} {lin:<11.3f} {time.monotonic() - t0:.0f}",
              flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
