"""Every unit at the edges of its input space: named vectors, the documented result.

Each table below names edge vectors of one unit (zero, the most negative value, the
largest value, ties, tiny values near zero, all-ones codes, saturation) and writes the
expected result down *from the unit's docstring contract*, not from its model: exact
codes where the contract makes the result exact (special values, powers of two,
exact formulas), otherwise the set of codes within the contract's documented error
bound of the ideal value. Each table is run through the bit-exact model and through the
RTL (``run_cycle_check``, random stalls, the table repeated four times in random
order); every output flag takes both values somewhere in its unit's table.

Audit of the units' own tests (issue 6), by edge category: z zero, n most negative,
x largest, a all-ones code (-1 signed), t ties, s tiny (+-1 ulp), o overflow
saturates, f each flag both 0 and 1 in an RTL run. "edge_inputs" is the model's edge
set, which every unit's RTL test runs (against the model).

=================  =====================================================================
unit               covered before this file / what this file adds
=================  =====================================================================
reciprocal         z n/a x a s o f (edge_inputs: 0, 1, 2**k, 2**k - 1, all ones);
                   ties n/a (exhaustive faithfulness). Adds: documented exact results
                   (1/2**k, Q = 0 saturation) and the binade carry, on the RTL too.
reflect            z n x a s t f, exhaustive at width 4. Adds: hand-derived R and
                   exponent of axis, parallel, perpendicular, extreme and tie vectors.
cube_face          z n x a s t f (ties z > y > x), clamp. Adds: face table per axis
                   and sign, three-way ties at the extremes, minor = major - 1.
arctan             z n x a s t o f (exhaustive RTL under ``long``). Adds: the
                   documented exact values and the clamp on both sides.
phong              z x a s o f; n/a negatives. Adds: 0**0, x = 1, n = 1, the clamp of
                   each input and of both.
normalize          z n x a s f (zero, clamped). Adds: exact axis results, the clamp of
                   the most negative code with the value it is taken as.
perspective        z n x a s o f for the planes; x, y never at 4095 before (pass-through
                   of the largest PIXEL code added); q <= 0, V = +-1, ties, exact
                   powers of two, both modes.
bump               z n x a s t o f. Adds: the exact N + A d formula on a constant map,
                   the tie 16383.5 -> 16384, disabled materials, saturation both sides.
texture_sampler    z n x a s t; no flags. Adds: nearest at -16.0 / +16 - ulp / -1
                   (wrap), the texel-edge rule, bilinear ties at the wrap seam.
cube_sampler       z n x a t; no flags. Adds: zero vector and disabled material black,
                   face centres and clamped corners for both roles' port names.
lighting           z x n o, no "all-ones" or tiny codes, no flags (saturating outputs).
                   Adds: exact diffuse/specular at N = L = R, light behind, zero N and
                   R, the most negative N, saturation of base and spec, reflectance
                   mode exact cube colours and the tiny cube colour 1.
blend              z x t o; spec never 1 ulp before. Adds: the exact formula on every
                   single term at its maximum, ties of spec and reflectivity, tiny terms
                   (and, where the blend has per-material modes, decal and mix).
depth_framebuffer  z x t (equal depth), passed both; x, y never at the buffer's corner
                   before, colour channels never 255 / 0 in all. Adds: all-ones depth
                   (never passes), the corner pixel, the buffers' contents.
rasterizer         records: fill rule, DDA carry, sub-pixel, off-screen, guard band
                   (``edge_screen_triangles``) in its own RTL test; hostile records run
                   through the whole pipeline in tests/test_robustness.py.
fragment/sideband  no numeric input space: covered by their own stall tests and by the
                   scoreboard of tests/test_robustness.py (every stream, in order).
=================  =====================================================================
"""

import math
from dataclasses import dataclass, field

import numpy as np
import pytest
from amaranth.hdl import Module
from amaranth.lib import wiring

import model.blend as model_blend
from hdl.arctan import ArctanRom
from hdl.blend import Blend
from hdl.bump import BumpEngine
from hdl.cube_face import CubeFaceSelector
from hdl.cube_sampler import CubeSampler
from hdl.depth_framebuffer import DepthFramebuffer
from hdl.lighting import Lighting
from hdl.normalize import Normalizer
from hdl.perspective import Perspective
from hdl.phong import DirectPhong
from hdl.reciprocal import Reciprocal
from hdl.reflect import ReflectedRay
from hdl.texture_sampler import TextureSampler
from model.arctan import ArctanParams, arctan_model
from model.blend import BlendParams, blend_model
from model.bump import BumpParams, bump_banks, bump_model
from model.cube_face import CubeFaceParams, cube_face_model
from model.cube_sampler import CubeSamplerParams, cube_banks, cube_sampler_model, random_faces
from model.depth_framebuffer import DepthFramebufferParams, depth_framebuffer_model
from model.formats import DEPTH
from model.lighting import MATERIAL_FIELDS, LightingParams, lighting_model, lighting_state
from model.normalize import NormalizeParams, normalize_model
from model.perspective import PerspectiveParams, perspective_model
from model.phong import PhongParams, phong_model
from model.rasterizer import PLANE_ATTRIBUTE, PLANE_FORMAT
from model.reciprocal import ReciprocalParams, reciprocal_model
from model.reflect import ReflectParams, reflect_model
from model.scene import ATTRIBUTES, Camera, Light, Material, Scene
from model.texture_sampler import TextureSamplerParams, texture_banks, texture_sampler_model
from tb.amaranth_sim import run_cycle_check
from tb.payload import fields_of
from tests.test_depth_framebuffer import WithBuffers
from tests.test_lighting import run_lighting_check
from tests.test_perspective import WithState as PerspectiveWithState
from tests.test_texture_sampler import MIXED_STATE, MapHarness


def near(value: float, tol: float) -> set:
    """The integer codes within ``tol`` ulps of ``value``."""
    return set(range(math.ceil(value - tol), math.floor(value + tol) + 1))


def round_away(v: int, s: int) -> int:
    """v / 2**s rounded to nearest, ties away from zero (the contracts' rounding)."""
    if s == 0:
        return v
    mag = (abs(v) + (1 << (s - 1))) >> s
    return mag if v >= 0 else -mag


@dataclass
class E:
    """One named edge vector: its inputs (other fields take the unit's defaults) and the
    documented outputs (a code, a set of allowed codes, or for "*" a predicate on the
    whole output)."""

    name: str
    inputs: dict
    want: dict


@dataclass
class Unit:
    build: object                 # () -> the component under test (or its harness)
    params: object                # its parameters, which the model takes
    model: object                 # (inputs) -> outputs
    defaults: dict
    cases: list
    flags: tuple = ()
    #: the table may be repeated in random order (not for a unit with memory)
    repeat: int = 4
    rtl: object = None            # (dut, inputs, expected, seed) -> CycleCheckResult
    after: dict = field(default_factory=dict)

    def inputs(self, repeat=1, seed=0):
        order = np.arange(len(self.cases))
        if repeat > 1:
            rng = np.random.default_rng(seed)
            order = np.concatenate([order] + [rng.permutation(order) for _ in range(repeat - 1)])
        return {k: np.array([self.cases[i].inputs.get(k, d) for i in order], dtype=np.int64)
                for k, d in self.defaults.items()}, order


def check_wants(unit: Unit, out: dict, order) -> list:
    bad = []
    for row, i in enumerate(order):
        case = unit.cases[i]
        got = {k: int(v[row]) for k, v in out.items()
               if np.ndim(v) == 1 and len(v) == len(order)}
        for k, want in case.want.items():
            ok = (want(got) if k == "*" else got[k] in want if isinstance(want, set)
                  else got[k] == want)
            if not ok:
                bad.append(f"{case.name}: {k} = {got.get(k, got)}, documented {want}")
    return bad


# ---------------------------------------------------------------------------------------
# The tables

def reciprocal_unit():
    F = 17

    def faithful(q):
        def ok(o):   # mant in [1, 2), error below one ulp of mant 2**-F 2**-shift
            return ((1 << F) <= o["mant"] < (2 << F) and 0 <= o["shift"] <= 24
                    and abs(o["mant"] * q - (1 << (F + o["shift"]))) < q and o["zero"] == 0)
        return ok

    cases = [E("zero saturates", {"q": 0}, {"mant": (2 << F) - 1, "shift": 0, "zero": 1}),
             E("one (tiny)", {"q": 1}, {"mant": 1 << F, "shift": 0, "zero": 0}),
             E("two", {"q": 2}, {"mant": 1 << F, "shift": 1, "zero": 0}),
             E("top power of two", {"q": 1 << 23}, {"mant": 1 << F, "shift": 23, "zero": 0})]
    for q, name in ((3, "three"), ((1 << 23) - 1, "below the top binade"),
                    ((1 << 23) + 1, "rounds up into the next binade"),
                    ((1 << 24) - 1, "all ones (largest)"), (0x555555, "alternating bits")):
        cases.append(E(name, {"q": q}, {"*": faithful(q)}))
    pr = ReciprocalParams()
    return Unit(Reciprocal, pr, lambda i: reciprocal_model(pr, i), {"q": 0}, cases, ("zero",))


def reflect_doc(n, e, out_width=18):
    """The contract, steps 4-5: R = 2 N (N.E) - (N.N) E exact, one block-float rounding."""
    d = sum(a * b for a, b in zip(n, e, strict=True))
    nn = sum(a * a for a in n)
    r = [2 * a * d - nn * b for a, b in zip(n, e, strict=True)]
    big = max(abs(v) for v in r)
    s = max(0, big.bit_length() - (out_width - 2))
    return {"rx": round_away(r[0], s), "ry": round_away(r[1], s), "rz": round_away(r[2], s),
            "exp": s, "zero": int(big == 0)}


def reflect_unit():
    lo, hi, one = -(1 << 15), (1 << 15) - 1, 1 << 14
    vecs = {
        "zero N": ((0, 0, 0), (one, 2, -3)),
        "zero E": ((one, 0, 0), (0, 0, 0)),
        "both zero": ((0, 0, 0), (0, 0, 0)),
        "parallel unit": ((one, 0, 0), (one, 0, 0)),
        "antiparallel": ((0, one, 0), (0, -one, 0)),
        "perpendicular": ((one, 0, 0), (0, one, 0)),
        "most negative everywhere": ((lo, lo, lo), (lo, lo, lo)),
        "largest everywhere": ((hi, hi, hi), (hi, hi, hi)),
        "widest R (contract's bound)": ((lo, lo, lo), (-(1 << 14), hi, hi)),
        "tiny": ((1, 0, 0), (1, 0, 0)),
        "tiny mixed": ((1, 1, 1), (-1, 0, 0)),
        "all-ones codes": ((-1, -1, -1), (-1, -1, -1)),
        "tie": ((40, 212, 132), (219, -106, 10)),
        "tie negated": ((40, 212, 132), (-219, 106, -10)),
    }
    cases = []
    for name, (n, e) in vecs.items():
        cases.append(E(name, dict(zip(("nx", "ny", "nz", "ex", "ey", "ez"), n + e,
                                      strict=True)), reflect_doc(n, e)))
    # hand-checked values of the contract
    assert reflect_doc((one, 0, 0), (one, 0, 0)) == {"rx": 1 << 15, "ry": 0, "rz": 0,
                                                     "exp": 27, "zero": 0}
    assert reflect_doc((lo,) * 3, (lo,) * 3)["rx"] == -3 << 14
    assert reflect_doc((40, 212, 132), (219, -106, 10))["ry"] == (1526400 + 128) >> 8
    return Unit(ReflectedRay, ReflectParams(), lambda i: reflect_model(ReflectParams(), i),
                dict.fromkeys(("nx", "ny", "nz", "ex", "ey", "ez"), 0), cases, ("zero",))


#: OpenGL face table: face -> (major axis, sc (axis, sign), tc (axis, sign))
FACES = {0: (0, (2, -1), (1, -1)), 1: (0, (2, 1), (1, -1)), 2: (1, (0, 1), (2, 1)),
         3: (1, (0, 1), (2, -1)), 4: (2, (0, 1), (1, -1)), 5: (2, (0, -1), (1, -1))}


def cube_face_doc(v, tol=0.5625, C=14):
    """Face by the major axis (ties z > y > x, a component >= 0 picks +), s and t within
    the measured 0.562 ulp of sc/|ma|, tc/|ma| (clamped to 1.0); zero -> +Z, 0, 0."""
    x, y, z = (abs(c) for c in v)
    axis = 2 if z >= y and z >= x else 1 if y >= x else 0
    face = 2 * axis + (0 if v[axis] >= 0 else 1)
    if x == y == z == 0:
        return {"face": 4, "s": 0, "t": 0, "zero": 1}
    _, (sa, ss), (ta, ts) = FACES[face]
    ma = abs(v[axis])

    def coord(a, sign):
        mag = min(abs(v[a]) / ma * (1 << C), 1 << C)
        allowed = {c for c in near(mag, tol) if 0 <= c <= 1 << C}
        return {sign * (1 if v[a] >= 0 else -1) * c for c in allowed}
    return {"face": face, "s": coord(sa, ss), "t": coord(ta, ts), "zero": 0}


def cube_face_unit():
    lo, hi = -(1 << 17), (1 << 17) - 1
    vecs = {"zero": (0, 0, 0), "+X": (1, 0, 0), "-X": (-5, 0, 0), "+Y": (0, 5, 0),
            "-Y": (0, -5, 0), "+Z": (0, 0, 9), "-Z tiny": (0, 0, -1),
            "-X most negative": (lo, 0, 0), "three-way tie": (7, 7, 7),
            "tie y = z, z negative": (0, 9, -9), "tie x = y": (9, -9, 0),
            "most negative everywhere": (lo, lo, lo), "largest everywhere": (hi, hi, hi),
            "minor = major - 1": (hi - 1, 0, hi), "half": (5, 10, 0),
            "all-ones codes": (-1, -1, -1), "largest against most negative": (hi, lo, 0)}
    cases = [E(name, {"vx": v[0], "vy": v[1], "vz": v[2]}, cube_face_doc(v))
             for name, v in vecs.items()]
    assert cube_face_doc((7, 7, 7)) == {"face": 4, "s": {16384}, "t": {-16384}, "zero": 0}
    return Unit(CubeFaceSelector, CubeFaceParams(), lambda i: cube_face_model(CubeFaceParams(), i),
                dict.fromkeys(("vx", "vy", "vz"), 0), cases, ("zero",))


def arctan_unit():
    one = 1 << 14

    def doc(a):
        if abs(a) > one:
            return {"y": one if a > 0 else -one, "clamped": 1}
        exact = 4 / math.pi * math.atan(a / one) * one
        return {"y": near(exact, 0.615) & set(range(-one, one + 1)), "clamped": 0}
    codes = {"zero": 0, "tiny": 1, "minus tiny (all ones)": -1, "one": one, "minus one": -one,
             "just below one": one - 1, "just above one": one + 1, "minus just above": -one - 1,
             "largest": (1 << 15) - 1, "most negative": -(1 << 15), "half": one >> 1,
             "segment boundary": 3 << 7, "segment boundary - 1": (3 << 7) - 1}
    cases = [E(name, {"a": a}, doc(a)) for name, a in codes.items()]
    assert doc(0)["y"] == {0} and doc(one)["y"] == {one} and doc(1)["y"] == {1}
    return Unit(ArctanRom, ArctanParams(), lambda i: arctan_model(ArctanParams(), i), {"a": 0},
                cases, ("clamped",))


def phong_unit():
    one, n1, nmax = 1 << 15, 1 << 4, 128 << 4

    def doc(x, n):
        clamped = int(x > one or n > nmax)
        xs, ns = min(x, one) / one, min(n, nmax) / 16
        if ns == 0 or xs == 1:
            y = one                          # n = 0 (0**0 = 1 too), x = 1: exactly 1.0
        elif xs == 0:
            y = 0
        elif ns == 1:
            y = min(x, one)                  # n = 1: x itself, exactly
        else:
            y = near(xs ** ns * one, 1.643)  # the measured maximum error
        return {"y": y, "clamped": clamped}
    pairs = {"0**0": (0, 0), "largest x, n = 0": ((1 << 16) - 1, 0), "x = 0, tiny n": (0, 1),
             "x = 0, largest n": (0, (1 << 12) - 1), "1**128": (one, nmax),
             "1 ** just above 128": (one, nmax + 1), "both largest": ((1 << 16) - 1, 4095),
             "just above 1.0, n = 2": (one + 1, 2 * n1), "half ** 1": (one >> 1, n1),
             "tiny x ** 1": (1, n1), "half ** 2": (one >> 1, 2 * n1),
             "just below 1 ** 128": (one - 1, nmax), "tiny x ** tiny n": (1, 1)}
    cases = [E(name, {"x": x, "n": n}, doc(x, n)) for name, (x, n) in pairs.items()]
    return Unit(DirectPhong, PhongParams(), lambda i: phong_model(PhongParams(), i),
                {"x": 0, "n": 0}, cases, ("clamped",))


def normalize_unit():
    lo = -(1 << 15)

    def doc(v):
        if v == (0, 0, 0):
            return {"ux": 0, "uy": 0, "uz": 0, "zero": 1, "clamped": 0}
        c = tuple(-(1 << 15) + 1 if a == lo else a for a in v)
        length = math.sqrt(sum(a * a for a in c))
        want = {f"u{k}": near(a / length * (1 << 14), 0.561) for k, a in zip("xyz", c,
                                                                             strict=True)}
        return {**want, "zero": 0, "clamped": int(lo in v)}
    vecs = {"zero": (0, 0, 0), "+x tiny": (1, 0, 0), "-z tiny (all ones)": (0, 0, -1),
            "most negative x": (lo, 0, 0), "most negative everywhere": (lo, lo, lo),
            "largest everywhere": ((1 << 15) - 1,) * 3, "tiny diagonal": (1, 1, 1),
            "3-4-0": (3, 4, 0), "2-3-6": (2, 3, -6), "all-ones codes": (-1, -1, -1),
            "most negative with largest": (lo, (1 << 15) - 1, 1)}
    cases = [E(name, dict(zip("xyz", v, strict=True)), doc(v)) for name, v in vecs.items()]
    assert doc((1, 0, 0))["ux"] == {1 << 14} and doc((lo, 0, 0))["ux"] == {-(1 << 14)}
    return Unit(Normalizer, NormalizeParams(), lambda i: normalize_model(NormalizeParams(), i),
                dict.fromkeys("xyz", 0), cases, ("zero", "clamped"))


BLEND_FIELDS = ("base_r", "base_g", "base_b", "spec_r", "spec_g", "spec_b", "tr", "tg", "tb",
                "cr", "cg", "cb", "er", "eg", "eb", "material")


class BlendHarness(wiring.Component):
    """Blend with its ``materials`` port tied to constant records: the state's fields,
    every other material field 0."""

    def __init__(self, dut, state):
        self.dut, self.state, self.latency, self.params = dut, state, dut.latency, dut.params
        super().__init__({"i": dut.signature.members["i"], "o": dut.signature.members["o"]})

    def elaborate(self, platform):
        m = Module()
        m.submodules.dut = dut = self.dut
        wiring.connect(m, wiring.flipped(self.i), dut.i)
        wiring.connect(m, dut.o, wiring.flipped(self.o))
        mats = self.state["materials"]
        recs = [{k: (int(mats[k][i]) if k in mats else [0] * n if n > 1 else 0)
                 for k, (_, n) in MATERIAL_FIELDS.items()} for i in range(8)]
        m.d.comb += dut.materials.eq(dut.materials.shape().const(recs))
        return m


def blend_unit():
    """Materials 0-3: "modulate" and "add" (the pipeline's semantics, pipeline.md step 6)
    with reflectivity 0, 1.0, 0.5, 2**-11. If the blend has per-material modes
    (``model.blend.TEXTURE_MODES``), 4-7 are decal/add 0, modulate/mix 1.0, decal/mix 0.5
    and modulate/mix 0.5, with their documented formula."""
    modes = hasattr(model_blend, "TEXTURE_MODES")
    refl = np.array([0, 2048, 1024, 1, 0, 2048, 1024, 1024])
    tex = np.array([0, 0, 0, 0, 1, 0, 1, 0]) if modes else np.zeros(8, np.int64)
    env = np.array([0, 0, 0, 0, 0, 1, 1, 1]) if modes else np.zeros(8, np.int64)
    st = {"materials": {"reflectivity": refl, "texture_mode": tex, "environment_mode": env}}
    F, one, top = 11, 1 << 11, 4095

    def doc(base, spec, t, c, e, mat):
        """L = b' c t + 255 spec 2**F (b' = 1.0 in decal), Y = w L + rho e 2**2F
        (w = 2**11, or 2**11 - rho in mix), out = min((Y + 2**(K-1)) >> K, 255) with
        K = 2F + 11; in modulate/add that is Y = 2**11 (base t C + 255 spec 2**F
        + rho e 2**(2F - 11))."""
        b = one if tex[mat] else base
        lit = b * c * t + 255 * spec * (1 << F)
        rho = int(refl[mat])
        w = 2048 - rho if env[mat] else 2048
        y = w * lit + rho * e * (1 << (2 * F))
        k = 2 * F + 11
        v = min((y + (1 << (k - 1))) >> k, 255)
        return {"red": v, "green": v, "blue": v}
    rows = {"all zero": (0, 0, 0, 0, 0, 0), "all largest": (top, top, 255, top, 255, 1),
            "white": (one, 0, 255, one, 0, 0), "texture 254": (one, 0, 254, one, 0, 0),
            "colour just below 1": (one, 0, 255, one - 1, 0, 0),
            "spec tie 0.5": (0, one >> 1, 0, 0, 0, 0),
            "spec just below the tie": (0, (one >> 1) - 1, 0, 0, 0, 0),
            "spec tiny": (0, 1, 0, 0, 0, 0), "spec 9 ulps": (0, 9, 0, 0, 0, 0),
            "spec largest saturates": (0, top, 0, 0, 0, 0),
            "base largest times half texture": (top, 0, 128, one, 0, 0),
            "base largest, colour largest, texture 1": (top, 0, 1, top, 0, 0),
            "tiny base, texture, colour": (1, 0, 1, 1, 0, 0),
            "env 255, reflectivity 1": (0, 0, 0, 0, 255, 1),
            "env 255, reflectivity 0.5 (tie)": (0, 0, 0, 0, 255, 2),
            "env 255, reflectivity 1 ulp": (0, 0, 0, 0, 255, 3),
            "env 255, reflectivity 0": (0, 0, 0, 0, 255, 0),
            "env tiny, reflectivity 1": (0, 0, 0, 0, 1, 1)}
    if modes:
        rows.update({
            "decal: zero base ignored": (0, 0, 255, one, 0, 4),
            "decal: largest base ignored, texture 128": (top, 0, 128, one, 0, 4),
            "mix, reflectivity 1: only env": (top, top, 255, top, 77, 5),
            "mix, reflectivity 1, env 0: black": (top, top, 255, top, 0, 5),
            "decal mix 0.5: tie": (0, 0, 255, one, 0, 6),
            "mix 0.5, lit largest (unclamped) plus env": (top, top, 255, top, 255, 7),
            "mix 0.5, tiny spec": (0, 1, 0, 0, 0, 7)})
    cases = []
    for name, (base, spec, t, c, e, mat) in rows.items():
        ins = {"material": mat}
        for ch in "rgb":
            ins.update({f"base_{ch}": base, f"spec_{ch}": spec, f"t{ch}": t, f"c{ch}": c,
                        f"e{ch}": e})
        cases.append(E(name, ins, doc(base, spec, t, c, e, mat)))
    assert doc(0, one >> 1, 0, 0, 0, 0)["red"] == 128      # 127.5 rounds up
    assert doc(one, 0, 255, one, 0, 0)["red"] == 255
    if modes:
        assert doc(0, 0, 255, one, 0, 6)["red"] == 128     # (1 - 0.5) 255 = 127.5
        assert doc(top, top, 255, top, 77, 5)["red"] == 77
    return Unit(lambda: BlendHarness(Blend(), st), BlendParams(),
                lambda i: blend_model(BlendParams(), i, st), dict.fromkeys(BLEND_FIELDS, 0),
                cases)


PERSPECTIVE_IN = ("x", "y", "q", *PLANE_FORMAT, "a00", "a10", "a20", "a01", "a11", "a21",
                  "material")


def perspective_unit(mode: str):
    """Homogeneous or linear state for every attribute. With F = frag_bits (32): q and
    the planes are V_norm 2**(F-2); powers of two make every step exact, so
    A = V_norm 2**(w - s) exactly (then saturated: the flag)."""
    state = dict.fromkeys(ATTRIBUTES, 1 if mode == "homogeneous" else 0)
    passthrough = {"x": 4095, "y": 4095, "material": 7, "a00": -(1 << 15), "a10": (1 << 15) - 1,
                   "a20": -1, "a01": 1, "a11": 0, "a21": -(1 << 15)}
    f = PerspectiveParams().frag_bits
    one = 1 << (f - 2)

    def expect(vnorm=None, code=None, zero_all=False):
        """Per plane: V_norm (exact), or the plane code for linear rounding, saturated."""
        out, flag = dict(passthrough), 0
        for pl, fmt in PLANE_FORMAT.items():
            s = int(fmt.signed)
            if zero_all:
                v = 0
            elif code is not None:
                v = round_away(code, f - 2 - (fmt.width - s))
            else:
                v = vnorm * (1 << (fmt.width - s))
            lo, hi = (-(1 << (fmt.width - 1)), (1 << (fmt.width - 1)) - 1) if s else (
                0, (1 << fmt.width) - 1)
            flag |= not lo <= v <= hi
            out[pl] = int(min(max(v, lo), hi))
        out["persp_clamped"] = int(flag or zero_all)
        return out

    def planes(v):
        return dict.fromkeys(PLANE_FORMAT, v)
    if mode == "homogeneous":
        rows = [("q zero: no reciprocal", 0, planes(one >> 1), expect(zero_all=True)),
                ("q all-ones (-1)", -1, planes(1), expect(zero_all=True)),
                ("q most negative", -(1 << (f - 1)), planes(one), expect(zero_all=True)),
                ("planes zero", one, planes(0), expect(0)),
                ("V = 0.5", one, planes(one >> 1), expect(0.5)),
                ("V = -1", one, planes(-one), expect(-1)),
                ("V = +1 saturates", one, planes(one), expect(1)),
                ("plane largest, clamped to +q", one, planes((1 << (f - 1)) - 1), expect(1)),
                ("plane most negative, clamped to -q", one, planes(-(1 << (f - 1))), expect(-1)),
                ("tiny q, V = 1", 1, planes(1), expect(1)),
                ("tiny q, planes zero", 1, planes(0), expect(0)),
                ("far q (2**20), V = 0.25", 1 << 20, planes(1 << 18), expect(0.25))]
    else:
        tie = 1 << (f - 18)   # half an LSB of the VECTOR planes (shift F - 17)
        rows = [("zero", one, planes(0), expect(0)),
                ("V = 0.5", one, planes(one >> 1), expect(0.5)),
                ("V = 1 saturates", one, planes(one), expect(1)),
                ("V = -1", one, planes(-one), expect(-1)),
                ("tie", one, planes(tie), expect(code=tie)),
                ("negative tie", one, planes(-tie), expect(code=-tie)),
                ("largest", one, planes((1 << (f - 1)) - 1), expect(code=(1 << (f - 1)) - 1)),
                ("most negative", one, planes(-(1 << (f - 1))), expect(code=-(1 << (f - 1)))),
                ("all-ones (-1)", one, planes(-1), expect(code=-1)),
                ("q zero does not matter", 0, planes(one >> 1), expect(0.5))]
    if mode == "linear":   # hand-checked: half a VECTOR LSB rounds away from zero
        assert rows[4][3]["nx"] == 1 and rows[5][3]["nx"] == -1 and rows[5][3]["depth"] == 0
    cases = [E(name, {"q": q, **pl, **passthrough}, want) for name, q, pl, want in rows]
    defaults = dict.fromkeys(PERSPECTIVE_IN, 0)
    assert set(PLANE_ATTRIBUTE) - {"q"} == set(PLANE_FORMAT)
    return Unit(lambda: PerspectiveWithState(Perspective(), state), PerspectiveParams(),
                lambda i: perspective_model(PerspectiveParams(), i, state), defaults, cases,
                ("persp_clamped",))


BUMP_IN = ("s", "t", "nx", "ny", "nz", "a00", "a10", "a20", "a01", "a11", "a21", "material")


def bump_unit():
    """A constant 16 x 16 bump map, (du, dv) = (64, -128) (0.5, -1.0): any filter gives
    D = d exactly, so N'_r = sat(round(N_r + (a_r0 du + a_r1 dv) / 2**7))."""
    bm = np.zeros((16, 16, 2), dtype=np.int8)
    bm[..., 0], bm[..., 1] = 64, -128
    lo, hi, one = -(1 << 15), (1 << 15) - 1, 1 << 14

    def doc(n, a, mat):
        if not MIXED_STATE["enable"][mat]:
            return {"nx": n[0], "ny": n[1], "nz": n[2], "bump_clamped": 0}
        out, flag = {}, 0
        for r, k in enumerate(("nx", "ny", "nz")):
            v = round_away(n[r] * 128 + a[r] * 64 + a[r + 3] * -128, 7)
            flag |= not lo <= v <= hi
            out[k] = min(max(v, lo), hi)
        return {**out, "bump_clamped": flag}
    rows = {"disabled material 5": ((lo, hi, 1), (hi,) * 6, 5, (lo, hi)),
            "disabled material 7": ((hi, lo, -1), (lo,) * 6, 7, (0, -1)),
            "zero matrix": ((lo, hi, -1), (0,) * 6, 0, (0, 0)),
            "saturates high": ((hi, 0, 0), (one, 0, 0, 0, 0, 0), 0, (-1, -1)),
            "saturates low (nearest)": ((0, lo, 0), (0, 0, 0, 0, one, 0), 1, (hi, lo)),
            "ties away from zero": ((0, 0, 0), (1, -1, 0, 0, 0, 1), 2, (0, 0)),
            "most negative matrix cancels": ((lo, lo, lo), (0, 0, 0, lo, lo, lo), 3, (lo, lo)),
            "largest everywhere: 16383.5 -> 16384": ((hi,) * 3, (hi,) * 6, 4, (hi, hi)),
            "all-ones normal": ((-1, -1, -1), (0,) * 6, 6, (-1, -1))}
    cases = []
    for name, (n, a, mat, st) in rows.items():
        ins = dict(zip(BUMP_IN, (*st, *n, *a, mat), strict=True))
        cases.append(E(name, ins, doc(n, a, mat)))
    assert doc((hi,) * 3, (hi,) * 6, 4)["nx"] == 16384
    banks = bump_banks(bm)
    return Unit(lambda: MapHarness(BumpEngine(map_width=16, map_height=16), banks, MIXED_STATE),
                BumpParams(map_width=16, map_height=16),
                lambda i: bump_model(BumpParams(map_width=16, map_height=16), i, MIXED_STATE,
                                     bm),
                dict.fromkeys(BUMP_IN, 0), cases, ("bump_clamped",))


def texture_image():
    img = np.zeros((16, 16, 3), dtype=np.uint8)
    i = np.arange(16)
    img[:, :, 0] = 17 * i[None, :]                  # red from the column
    img[:, :, 1] = 17 * i[:, None]                  # green from the row
    img[:, :, 2] = (16 * i[None, :] + i[:, None] * 5) % 256
    return img


def texture_unit():
    """16 x 16 map (u code 512 per texel, 8192 per repeat); MIXED_STATE: material 0
    bilinear, 1 nearest, 5 and 7 without a texture."""
    img = texture_image().astype(np.int64)

    def texel(i, j):
        return dict(zip(("tr", "tg", "tb"), (int(c) for c in img[j % 16, i % 16]), strict=True))

    def mean(*ij):  # exact bilinear weights, rounded half up (ties away from zero)
        s = sum(img[j % 16, i % 16] for i, j in ij)
        k = len(ij)
        return dict(zip(("tr", "tg", "tb"), (int((2 * c + k) // (2 * k)) for c in s),
                        strict=True))
    lo, hi = -(1 << 17), (1 << 17) - 1
    white = {"tr": 255, "tg": 255, "tb": 255}
    rows = [("no texture (5)", (1234, -77, 5), white),
            ("no texture (7), extremes", (lo, hi, 7), white),
            ("nearest at 0", (0, 0, 1), texel(0, 0)),
            ("nearest at -16.0 (most negative)", (lo, lo, 1), texel(0, 0)),
            ("nearest at 16 - ulp (largest)", (hi, hi, 1), texel(15, 15)),
            ("nearest at -1 ulp (all ones) wraps", (-1, -1, 1), texel(15, 15)),
            ("nearest on a texel edge picks the right one", (4 * 512, 2 * 512, 1), texel(4, 2)),
            ("bilinear at a texel centre", (3 * 512 + 256, 5 * 512 + 256, 0), texel(3, 5)),
            ("bilinear halfway (tie)", (4 * 512, 5 * 512 + 256, 0), mean((3, 5), (4, 5))),
            ("bilinear at the wrap seam", (0, 5 * 512 + 256, 0), mean((15, 5), (0, 5))),
            ("bilinear at -16.0: four texels", (lo, lo, 0),
             mean((15, 15), (0, 15), (15, 0), (0, 0)))]
    assert mean((3, 5), (4, 5))["tr"] == 60          # (51 + 68) / 2 = 59.5
    cases = [E(name, {"u": u, "v": v, "material": mat}, want) for name, (u, v, mat), want in rows]
    banks = texture_banks(img.astype(np.uint8))
    p = TextureSamplerParams(map_width=16, map_height=16)
    return Unit(lambda: MapHarness(TextureSampler(map_width=16, map_height=16), banks,
                                   MIXED_STATE), p,
                lambda i: texture_sampler_model(p, i, MIXED_STATE, img.astype(np.uint8)),
                {"u": 0, "v": 0, "material": 0}, cases)


def cube_unit(role: str):
    """Face size 8: s = t = 0 is texel coordinate 3.5 (bilinear: the 4 centre texels,
    nearest: texel 4); s = +-1 clamps to texel 7 / 0 with weight 0 for the neighbour."""
    faces = random_faces(np.random.default_rng(5), 8).astype(np.int64)
    names = ("dr", "dg", "db") if role == "diffuse" else ("er", "eg", "eb")
    ins = ("nx", "ny", "nz") if role == "diffuse" else ("rx", "ry", "rz")

    def texel(f, i, j):
        return dict(zip(names, (int(c) for c in faces[f, j, i]), strict=True))

    def centre(f):
        s = faces[f, 3, 3] + faces[f, 3, 4] + faces[f, 4, 3] + faces[f, 4, 4]
        return dict(zip(names, (int((2 * c + 4) // 8) for c in s), strict=True))
    lo, hi = -(1 << 17), (1 << 17) - 1
    black = dict.fromkeys(names, 0)
    rows = [("disabled material", (hi, 0, 0), 5, black),
            ("zero vector, bilinear", (0, 0, 0), 0, black),
            ("zero vector, nearest", (0, 0, 0), 1, black),
            ("+X axis, nearest", (1, 0, 0), 1, texel(0, 4, 4)),
            ("-Z most negative, nearest", (0, 0, lo), 1, texel(5, 4, 4)),
            ("+X axis, bilinear", (hi, 0, 0), 0, centre(0)),
            ("-Y tiny, bilinear", (0, -1, 0), 2, centre(3)),
            ("corner (7, 7, 7): +Z, s = 1, t = -1", (7, 7, 7), 0, texel(4, 7, 0)),
            ("corner, nearest", (7, 7, 7), 1, texel(4, 7, 0)),
            ("most negative corner: -Z, s = t = 1", (lo, lo, lo), 0, texel(5, 7, 7)),
            ("largest corner", (hi, hi, hi), 3, texel(4, 7, 0)),
            ("all-ones codes: -Z corner", (-1, -1, -1), 1, texel(5, 7, 7))]
    cases = [E(name, {**dict(zip(ins, v, strict=True)), "material": mat}, want)
             for name, v, mat, want in rows]
    img = faces.astype(np.uint8)
    banks = cube_banks(img)
    in_width = 18

    def build():
        return MapHarness(CubeSampler(role=role, face_size=8, in_width=in_width), banks,
                          MIXED_STATE)
    p = CubeSamplerParams(role=role, face_size=8, in_width=in_width)
    return Unit(build, p, lambda i: cube_sampler_model(p, i, MIXED_STATE, img),
                {**dict.fromkeys(ins, 0), "material": 0}, cases)


LIGHT_IN = ("nx", "ny", "nz", "rx", "ry", "rz", "px", "py", "pz", "material", "dr", "dg", "db",
            "sr", "sg", "sb")


def lighting_unit(mode: str):
    """One directional light from +z (diffuse 1.0, specular at the largest colour
    2 - 2**-11), global ambient 0.25. Materials: 0 ambient 1, diffuse 0.5, specular 0.5,
    shininess 10; 1 emission at the largest colour; 2 black; 3 specular at the largest
    colour, shininess 0. Unit vectors along z are exact, so diff = 1, x = 1, x**n = 1:
    base = 0.25 + 0.5 = 0.75 (1536) exactly, spec = 0.5 (2 - 2**-11) = 2047.5 codes,
    the one rounding's tie: 2048; material 3: (2 - 2**-11)**2 saturates at 4095."""
    big = 2 - 2 ** -11
    mats = {"m0": Material(ambient=np.ones(3), diffuse=np.full(3, 0.5),
                           specular=np.full(3, 0.5), shininess=10.0),
            "m1": Material(emission=np.full(3, big), ambient=np.zeros(3)),
            "m2": Material(ambient=np.zeros(3), diffuse=np.zeros(3)),
            "m3": Material(ambient=np.zeros(3), diffuse=np.zeros(3),
                           specular=np.full(3, big), shininess=0.0)}
    sun = Light(position=np.array([0.0, 0.0, 1.0, 0.0]), specular=np.full(3, big))
    cam = Camera(eye=np.zeros(3), target=np.array([0.0, 0.0, -1.0]), up=np.array([0, 1.0, 0]))
    sc = Scene(camera=cam, width=8, height=8, meshes=[], materials=mats,
               lights=[sun], global_ambient=np.full(3, 0.25),
               lighting=mode)
    st = lighting_state(sc, 1.0)
    one, r1 = 1 << 14, 1 << 16
    lo = -(1 << 15)

    def col(base, spec):
        return {**{f"base_{c}": base for c in "rgb"}, **{f"spec_{c}": spec for c in "rgb"}}
    if mode == "directphong":
        rows = [("facing the light, R on it (spec tie)", (0, 0, one), (0, 0, r1), 0,
                 col(1536, 2048)),
                ("light behind", (0, 0, -one), (0, 0, r1), 0, col(512, 0)),
                ("zero N", (0, 0, 0), (0, 0, r1), 0, col(512, 0)),
                ("zero R", (0, 0, one), (0, 0, 0), 0, col(1536, 0)),
                ("R away from the light", (0, 0, one), (0, 0, -r1), 0, col(1536, 0)),
                ("most negative N (clamped, away)", (lo, lo, lo), (0, 0, r1), 0, col(512, 0)),
                ("tiny N (1 ulp) towards the light", (0, 0, 1), (0, 0, 1), 0, col(1536, 2048)),
                ("specular saturates", (0, 0, one), (0, 0, r1), 3, col(0, 4095)),
                ("emission at the largest code", (0, 0, one), (0, 0, r1), 1, col(4095, 0)),
                ("black material", (0, 0, one), (0, 0, r1), 2, col(0, 0)),
                ("unused material 7 (all zero)", (0, 0, one), (0, 0, r1), 7, col(0, 0))]
        colours = (0, 0, 0, 0, 0, 0)
    else:
        rows = [("cube colours 255", (0, 0, 0), (0, 0, 0), 0, col(1536, 1024)),
                ("cube colours 0", (lo, lo, lo), ((1 << 17) - 1,) * 3, 0, col(512, 0)),
                ("cube colour 1 (tiny)", (0, 0, one), (0, 0, r1), 0,
                 col(near(2048 * (0.25 + 0.5 / 255), 0.57), near(2048 * 0.5 / 255, 0.57))),
                ("specular saturates", (0, 0, one), (0, 0, r1), 3, col(0, 4095)),
                ("emission saturates", (0, 0, one), (0, 0, r1), 1, col(4095, 0))]
        colours = None
    cases = []
    for k, (name, n, r, mat, want) in enumerate(rows):
        if mode == "directphong":
            d = s = colours[:3]
        else:
            d = s = (255, 255, 255) if k in (0, 3, 4) else (0, 0, 0) if k == 1 else (1, 1, 1)
        ins = dict(zip(LIGHT_IN, (*n, *r, 0, 0, -(10 << 8), mat, *d, *s), strict=True))
        cases.append(E(name, ins, want))
    p = LightingParams()

    def rtl(dut, inputs, expected, seed):
        return run_lighting_check(dut, st, inputs, expected, seed=seed)
    return Unit(Lighting, p, lambda i: lighting_model(p, i, st), dict.fromkeys(LIGHT_IN, 0),
                cases, rtl=rtl)


def depth_unit():
    """An 8 x 4 buffer (x_bits 3, y_bits 2), cleared to all ones; GL_LESS."""
    top = DEPTH.max_code
    seq = [("all-ones depth never passes the cleared buffer", 0, 0, top, 0),
           ("just in front of the cleared buffer", 0, 0, top - 1, 1),
           ("equal depth does not overwrite", 0, 0, top - 1, 0),
           ("zero depth passes", 0, 0, 0, 1),
           ("zero again: equal", 0, 0, 0, 0),
           ("the corner pixel, tiny depth", 7, 3, 1, 1),
           ("middle depth", 1, 0, 1 << 23, 1),
           ("behind by one", 1, 0, (1 << 23) + 1, 0),
           ("in front by one", 1, 0, (1 << 23) - 1, 1),
           ("corner again, behind", 7, 3, 2, 0)]
    cases, depth, color = [], {}, {}
    for k, (name, x, y, d, passed) in enumerate(seq):
        rgb = ((37 * k) % 256, 255 if k % 2 else 0, 255 - k)
        frag = {"x": x, "y": y, "depth": d, "red": rgb[0], "green": rgb[1], "blue": rgb[2]}
        cases.append(E(name, frag, {**frag, "passed": passed}))   # reported unchanged
        if passed:
            depth[y * 8 + x] = d
            color[y * 8 + x] = rgb[0] | rgb[1] << 8 | rgb[2] << 16
    p = DepthFramebufferParams(x_bits=3, y_bits=2)
    want_depth = [depth.get(a, top) for a in range(32)]
    want_color = [color.get(a, 0) for a in range(32)]

    def model(inputs):
        return depth_framebuffer_model(p, inputs)

    def rtl(dut, inputs, expected, seed):
        got = {}

        def read(ctx):
            got["depth"] = [ctx.get(dut.depth.data[a]) for a in range(32)]
            got["color"] = [ctx.get(dut.color.data[a]) for a in range(32)]
        res = run_cycle_check(dut, inputs, expected, seed=seed, after=read)
        assert got["depth"] == want_depth and got["color"] == want_color
        return res
    return Unit(lambda: WithBuffers(DepthFramebuffer(x_bits=3, y_bits=2)), p, model,
                {k: 0 for k in ("x", "y", "depth", "red", "green", "blue")}, cases,
                ("passed",), repeat=1, rtl=rtl,
                after={"depth": want_depth, "color": want_color})


UNITS = {
    "reciprocal": reciprocal_unit, "reflect": reflect_unit, "cube_face": cube_face_unit,
    "arctan": arctan_unit, "phong": phong_unit, "normalize": normalize_unit,
    "blend": blend_unit, "perspective_homogeneous": lambda: perspective_unit("homogeneous"),
    "perspective_linear": lambda: perspective_unit("linear"), "bump": bump_unit,
    "texture_sampler": texture_unit, "cube_sampler_environment": lambda: cube_unit("environment"),
    "cube_sampler_diffuse": lambda: cube_unit("diffuse"),
    "lighting_directphong": lambda: lighting_unit("directphong"),
    "lighting_reflectance": lambda: lighting_unit("reflectance"), "depth_framebuffer": depth_unit,
}


@pytest.mark.parametrize("name", list(UNITS))
def test_model_gives_the_documented_edge_results(name):
    unit = UNITS[name]()
    inputs, order = unit.inputs()
    out = unit.model(inputs)
    bad = check_wants(unit, out, order)
    assert not bad, "\n".join(bad)
    if unit.after:   # the buffers too
        assert out["depth_buffer"].tolist() == unit.after["depth"]
        assert out["color_buffer"].tolist() == unit.after["color"]


@pytest.mark.parametrize("name", list(UNITS))
def test_rtl_gives_the_documented_edge_results(name):
    """The table four times over (in random order after the first), under random stalls,
    cycle by cycle; the expected words are the model's, which must meet the table."""
    unit = UNITS[name]()
    inputs, order = unit.inputs(repeat=unit.repeat, seed=len(name))
    out = unit.model(inputs)
    bad = check_wants(unit, out, order)
    assert not bad, "\n".join(bad)
    dut = unit.build()
    inner = getattr(dut, "dut", getattr(dut, "unit", dut))
    assert inner.params == unit.params
    out_fields = [f for f, _, _, _ in fields_of(dut.o.payload.shape())]
    expected = {k: out[k] for k in out_fields}
    run = unit.rtl or (lambda d, i, x, seed: run_cycle_check(d, i, x, seed=seed))
    res = run(dut, inputs, expected, 7)
    assert res.transfers_out == len(order)
    assert res.stalled_cycles > 0


@pytest.mark.parametrize("name", [n for n in UNITS if UNITS[n]().flags])
def test_every_flag_documented_both_ways(name):
    """Each output flag of the unit is documented as 0 for some edge vector and 1 for
    another, so the model and RTL runs above see both."""
    unit = UNITS[name]()
    for flag in unit.flags:
        seen = {c.want[flag] for c in unit.cases if flag in c.want}
        assert seen == {0, 1}, (flag, seen)


def test_tables_cover_every_category():
    """Counted over every table: each category of the issue occurs."""
    total = sum(len(UNITS[n]().cases) for n in UNITS)
    names = " ".join(c.name for n in UNITS for c in UNITS[n]().cases).lower()
    for word in ("zero", "most negative", "largest", "tie", "tiny", "all-ones", "saturat"):
        assert word in names, word
    assert total > 180
