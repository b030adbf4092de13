# amaranth: UnusedElaboratable=no
# (components whose constructor raises are never elaborated, by design)

import numpy as np
import pytest
from amaranth.hdl import Fragment

import hdl.lighting
import hdl.normalize
import hdl.phong
import hdl.pipeline
import hdl.reciprocal
from hdl.lighting import LIGHTING_LATENCY, Lighting
from model.formats import COLOR, POSITION, VECTOR
from model.lighting import (
    INPUT_FIELDS,
    LIGHTS,
    OUTPUT_FIELDS,
    STATE_SETTLE,
    LightingCycleModel,
    LightingParams,
    accuracy,
    check_state,
    edge_inputs,
    expand_unorm8,
    lighting_model,
    lighting_reference,
    lighting_state,
    random_inputs,
    random_scene,
    rounds,
    schedule,
    state_records,
)
from model.scene import Camera, Light, Material, Scene
from tb.amaranth_sim import CycleCheckResult, run_cycle_check

# ---------------------------------------------------------------------------------------
# Cycle-by-cycle check: tb/amaranth_sim.py's harness with the state ports driven and the
# lighting stage's own cycle model (a pixel takes K rounds in the first stage).


def run_lighting_check(dut, state: dict, inputs: dict, expected: dict, *, seed: int = 0,
                       p_valid: float = 0.75, p_ready: float = 0.75) -> CycleCheckResult:
    """Drive every vector through ``dut`` with ``state`` on its state ports and check
    o.valid, o.payload and i.ready at every clock against LightingCycleModel."""
    k_rounds = rounds(state, dut.params.light_channels)
    recs = state_records(state)
    return run_cycle_check(dut, inputs, expected, seed=seed, p_valid=p_valid,
                           p_ready=p_ready, model=LightingCycleModel(dut.latency, k_rounds),
                           ports={k: recs[k] for k in ("materials", "lights",
                                                       "global_ambient", "mode")},
                           clocks_per_vector=k_rounds)


# ---------------------------------------------------------------------------------------
# Scenes

def _scene(lights, materials=None, lighting="directphong", ambient=(0.2, 0.2, 0.2)):
    cam = Camera(eye=np.zeros(3), target=np.array([0, 0, -1.0]), up=np.array([0, 1.0, 0]))
    mats = materials or {"m0": Material(specular=np.full(3, 0.5), shininess=10)}
    return Scene(camera=cam, width=8, height=8, meshes=[], materials=mats, lights=lights,
                 global_ambient=np.array(ambient), lighting=lighting)


def edge_state(channels=2):
    """Spot lights with exponents 0 and 128 and cutoffs 90 and 5 degrees, a light of
    k0 = 1/16 (att up to 16), saturating colours, shininess 0 and 128."""
    rng = np.random.default_rng(21)
    sc = random_scene(rng, n_spots=3, n_directional=2, bright=True)
    sc.lights[0].spot_exponent, sc.lights[0].spot_cutoff_deg = 0.0, 90.0
    sc.lights[1].spot_exponent, sc.lights[1].spot_cutoff_deg = 128.0, 5.0
    sc.lights[7].attenuation = (1 / 16, 0.0, 0.0)
    return lighting_state(sc, 1.0, light_channels=channels)


def _inputs(p, state, n, seed):
    rnd = random_inputs(p, np.random.default_rng(seed), n, state)
    edg = edge_inputs(p, state)
    return {k: np.concatenate([edg[k], rnd[k]]) for k in INPUT_FIELDS}


# ---------------------------------------------------------------------------------------
# Model against float64

@pytest.fixture(scope="module")
def report():
    return accuracy()


def test_model_accuracy(report):
    """Base within 2 COLOR ulps, spec within 6.5 (the exponent amplifies the base x's
    quantisation: dy = n x^(n-1) dx), mean 0.3; reflectance mode correctly rounded
    up to 0.07 ulp."""
    assert report["inputs"] > 230_000
    assert report["max_err_ulp_base"] < 2.0
    assert report["max_err_ulp_spec"] < 6.5
    assert report["max_err_ulp_spec_by_shininess"]["1-16"] < 1.2
    assert report["mean_err_ulp"] < 0.32
    assert report["share_within_1_ulp"] > 0.98
    assert report["discontinuity_fragments"] < 0.01 * report["fragments_total"]
    assert report["reflectance_max_err_ulp"] < 0.57
    assert report["multipliers"] == {"shared": 23, "per_channel": 33, "total": 89}


def test_model_fewer_vector_bits_lose_accuracy():
    """S1.14 unit vectors (the VECTOR format) would triple the specular error."""
    r14 = accuracy(LightingParams(vec_frac=14), scenes=3, n=5000)
    r16 = accuracy(LightingParams(), scenes=3, n=5000)
    assert r14["max_err_ulp_spec"] > 2 * r16["max_err_ulp_spec"]


def test_model_single_light_by_hand():
    """One white local light straight above a fragment, k0 = 2: base = emission +
    ga ma + (la ma + ld md) / 2, spec = ls ms / 2 (R on L^, any shininess)."""
    mat = Material(emission=np.full(3, 0.1), ambient=np.full(3, 0.5),
                   diffuse=np.full(3, 0.5), specular=np.full(3, 0.5), shininess=128)
    light = Light(position=np.array([0, 10.0, 0, 1]), ambient=np.full(3, 0.25),
                  attenuation=(2.0, 0.0, 0.0))
    st = lighting_state(_scene([light], {"m": mat}, ambient=(0.5, 0.5, 0.5)), 1.0,
                        origin=np.zeros(3))
    v = {k: np.zeros(1, dtype=np.int64) for k in INPUT_FIELDS}
    v["ny"][:] = 1 << VECTOR.frac
    v["ry"][:] = 1 << 16
    out = lighting_model(LightingParams(), v, st)
    base = 0.1 + 0.25 + (0.25 * 0.5 + 0.5) / 2
    assert out["base_r"][0] == round(base * 2048) and out["spec_g"][0] == 512


def test_model_reflectance_mode_exact():
    """base = em + ga ma + (d/255) md and spec = (s/255) ms, within 0.57 ulp of the
    exact value for every cube colour code."""
    st = lighting_state(random_scene(np.random.default_rng(2), lighting="reflectance"), 1.0)
    p = LightingParams()
    v = {k: np.zeros(256 * 8, dtype=np.int64) for k in INPUT_FIELDS}
    code = np.tile(np.arange(256), 8)
    v["material"] = np.repeat(np.arange(8), 256)
    for k in ("dr", "dg", "db", "sr", "sg", "sb"):
        v[k] = code
    out = lighting_model(p, v, st)
    ref = lighting_reference(p, v, st)
    got = np.stack([out[f"base_{c}"] for c in "rgb"], -1) * COLOR.ulp
    assert np.abs(got - ref["base"]).max() < 0.57 * COLOR.ulp
    assert np.array_equal(expand_unorm8(np.array([0, 127, 128, 255])), [0, 32639, 32897, 65536])


def test_model_saturates():
    """Bright lights and materials: outputs clamp at 4095, never wrap."""
    p = LightingParams()
    st = edge_state()
    v = _inputs(p, st, 4000, 5)
    out = lighting_model(p, v, st)
    for k in OUTPUT_FIELDS:
        assert out[k].min() >= 0 and out[k].max() <= COLOR.max_code
    assert np.mean(out["base_r"] == COLOR.max_code) > 0.05


def test_model_light_behind_and_zero_vectors():
    """Light exactly behind N': no diffuse, no specular; zero N' or zero R: no
    specular; L = 0: no diffuse or specular, only the attenuated ambient."""
    mat = Material(emission=np.zeros(3), ambient=np.full(3, 0.5), diffuse=np.ones(3),
                   specular=np.ones(3), shininess=1)
    light = Light(position=np.array([0, 0, 10.0, 1]), ambient=np.full(3, 0.5))
    st = lighting_state(_scene([light], {"m": mat}, ambient=(0, 0, 0)), 1.0,
                        origin=np.zeros(3))
    p = LightingParams()
    one = 1 << VECTOR.frac
    rows = [  # nz, rz, pz
        (-one, 1 << 16, 0), (0, 1 << 16, 0), (one, 0, 0), (one, 1 << 16, 10 << 8)]
    v = {k: np.zeros(len(rows), dtype=np.int64) for k in INPUT_FIELDS}
    for i, (nz, rz, pz) in enumerate(rows):
        v["nz"][i], v["rz"][i], v["pz"][i] = nz, rz, pz
    out = lighting_model(p, v, st)
    amb = round(0.25 * 2048)
    assert out["spec_r"].tolist() == [0, 0, 0, 0]
    assert out["base_r"].tolist() == [amb, amb, amb + 2048, amb]


def test_model_spot_cone_edge():
    """Fragments across the cone edge: inside c^e, outside 0; e = 0 is a hard edge."""
    light = Light(position=np.array([0, 0, 0, 1.0]), spot_direction=np.array([0, 0, -1.0]),
                  spot_cutoff_deg=30.0, spot_exponent=0.0, ambient=np.zeros(3))
    mat = Material(emission=np.zeros(3), ambient=np.zeros(3), diffuse=np.ones(3))
    st = lighting_state(_scene([light], {"m": mat}, ambient=(0, 0, 0)), 1.0,
                        origin=np.zeros(3))
    p = LightingParams()
    ang = np.radians(np.array([29.9, 29.99, 30.01, 30.1]))
    dist = 100 << POSITION.frac
    v = {k: np.zeros(4, dtype=np.int64) for k in INPUT_FIELDS}
    v["px"] = np.round(np.sin(ang) * dist).astype(np.int64)
    v["pz"] = -np.round(np.cos(ang) * dist).astype(np.int64)
    v["nx"] = -np.round(np.sin(ang) * (1 << 14)).astype(np.int64)  # facing the light
    v["nz"] = np.round(np.cos(ang) * (1 << 14)).astype(np.int64)
    out = lighting_model(p, v, st)
    assert out["base_r"][2:].tolist() == [0, 0]
    assert min(out["base_r"][:2]) > 2000


# ---------------------------------------------------------------------------------------
# State and schedule

def test_state_layout_and_placement():
    st = lighting_state(random_scene(np.random.default_rng(4), n_lights=6, n_spots=3), 1.0,
                        light_channels=2)
    check_state(st)
    lt = st["lights"]
    assert lt["enabled"].sum() == 6 and lt["spot"].sum() == 3
    sched = schedule(st, 2)
    assert sorted(len(s) for s in sched) == [4, 5]  # 9 slots over 2 channels
    assert rounds(st, 2) == 5 and rounds(st, 1) == 9 and rounds(st, 4) == 3
    assert all(light % 2 == c for c, s in enumerate(sched) for light, _ in s)
    recs = state_records(st)
    assert len(recs["lights"]) == LIGHTS and recs["lights"][0].keys() == lt.keys()
    refl = lighting_state(random_scene(np.random.default_rng(4), lighting="reflectance"), 1)
    assert rounds(refl, 2) == 1 and schedule(refl, 2) == [[], []]


def test_state_quantisation():
    light = Light(position=np.array([1.0, 2.0, -3.0, 1.0]), attenuation=(1.0, 0.5, 0.25),
                  spot_cutoff_deg=45.0, spot_exponent=10.0,
                  spot_direction=np.array([0, 0, -2.0]))
    sun = Light(position=np.array([0, 3.0, 4.0, 0.0]))
    st = lighting_state(_scene([light, sun]), 4.0, origin=np.array([1.0, 0, 0]),
                        light_channels=1)
    lt = st["lights"]
    assert lt["position"][0].tolist() == [0, 8 * 256, -12 * 256]
    assert lt["directional"].tolist()[:2] == [0, 1]
    assert lt["position"][1].tolist() == [0, round(0.6 * 16384), round(0.8 * 16384)]
    assert lt["spot_direction"][0].tolist() == [0, 0, -16384]
    assert lt["spot_cos_cutoff"][0] == round(np.cos(np.pi / 4) * 32768)
    assert lt["k0"][0] == 1 << 16
    # k1 per code: 0.5 / (4 * 256) = 2**-11 = mant 2**(1 - shift)
    k1 = lt["k1_mant"][0] * 2.0 ** (1 - lt["k1_shift"][0])
    k2 = lt["k2_mant"][0] * 2.0 ** (1 - lt["k2_shift"][0])
    assert k1 == 0.5 / 1024 and k2 == 0.25 / 1024 ** 2
    assert lt["k1_mant"][0] == 1 << 15


@pytest.mark.parametrize("change, message", [
    (lambda s: s.lights.extend([Light(position=np.ones(4))] * 9), "the hardware holds 8"),
    (lambda s: s.materials.update({f"x{i}": Material() for i in range(8)}), "9 materials"),
    (lambda s: setattr(s.lights[0], "attenuation", (0.0, 0.0, 0.0)), "all zero"),
    (lambda s: setattr(s.lights[0], "attenuation", (1.0, -1.0, 0.0)), "negative"),
    (lambda s: setattr(s.lights[0], "attenuation", (70000.0, 0.0, 0.0)), "k0"),
    (lambda s: setattr(s.lights[0], "position", np.array([600.0, 0, 0, 1])), "POSITION range"),
    (lambda s: setattr(s.lights[0], "position", np.zeros(4)), "no direction"),
    (lambda s: setattr(s.lights[0], "diffuse", np.array([2.5, 0, 0])), "outside"),
    (lambda s: setattr(s.lights[0], "spot_cutoff_deg", 120.0), "spot cutoff"),
    (lambda s: setattr(s.lights[0], "spot_exponent", 200.0), "spot exponent"),
    (lambda s: setattr(s.materials["m0"], "shininess", 129.0), "shininess"),
    (lambda s: setattr(s.materials["m0"], "reflectivity", 1.5), "reflectivity"),
    (lambda s: setattr(s, "lighting", "gouraud"), "lighting"),
])
def test_state_rejects(change, message):
    mat = Material(environment="env")
    sc = _scene([Light(position=np.array([0, 1.0, 0, 1]), spot_cutoff_deg=30)], {"m0": mat})
    change(sc)
    with pytest.raises(ValueError, match=message):
        lighting_state(sc, 1.0)


def test_state_rejects_bad_arguments():
    sc = _scene([])
    for kwargs, message in (({"light_channels": 3}, "light_channels"),
                            ({"rotation": np.eye(2)}, "rotation")):
        with pytest.raises(ValueError, match=message):
            lighting_state(sc, 1.0, **kwargs)
    with pytest.raises(ValueError, match="position_scale"):
        lighting_state(sc, 0.0)
    st = lighting_state(sc, 1.0)
    st["lights"]["k1_shift"][0] = 64
    with pytest.raises(ValueError, match=r"lights\.k1_shift"):
        check_state(st)
    st = lighting_state(sc, 1.0)
    st["mode"] = 2
    with pytest.raises(ValueError, match="mode"):
        check_state(st)


def test_model_rejects_out_of_range_input():
    st = lighting_state(_scene([]), 1.0)
    v = {k: np.zeros(1, dtype=np.int64) for k in INPUT_FIELDS}
    v["material"][0] = 8
    with pytest.raises(ValueError, match="material has codes"):
        lighting_model(LightingParams(), v, st)


# ---------------------------------------------------------------------------------------
# Cycle model

def test_cycle_model_rounds():
    """K = 3, never stalled: a pixel is accepted every 3 clocks and leaves latency + K + 1
    clocks after its acceptance (its last round latency + 2 after, two clocks through
    the output FIFO)."""
    m = LightingCycleModel(5, 3, settle=0)
    accepted, out = [], []
    for t in range(30):
        v, tok, _ = m.outputs(True)
        if v:
            out.append((t, tok))
        if m.clock(True, t, True):
            accepted.append(t)
    assert accepted[:4] == [0, 3, 6, 9]
    assert out[:3] == [(9, 0), (12, 3), (15, 6)]


@pytest.mark.parametrize("credits, per_clock", [(9, True), (8, False)])
def test_cycle_model_credits_sustain_one_per_clock(credits, per_clock):
    """K = 1, output always ready: a pixel holds its credit latency + 2 clocks, so
    latency + 3 credits take a pixel at every clock and one fewer cannot."""
    m = LightingCycleModel(6, 1, settle=0, credits=credits)
    accepted = [t for t in range(200) if m.clock(True, t, True)]
    assert (accepted[-100:] == list(range(100, 200))) == per_clock


def test_cycle_model_stalled_output_fills_the_fifo():
    """o never ready: exactly ``credits`` pixels are taken, then i.ready stays low."""
    m = LightingCycleModel(5, 2, settle=0, credits=4)
    accepted = [t for t in range(60) if m.clock(True, t, False)]
    assert accepted == [0, 2, 4, 6]
    assert m.outputs(False)[2] is False
    assert m.outputs(False)[:2] == (True, 0)
    assert len(m.fifo) == 3


def test_cycle_model_random_stalls_keep_order():
    """Random valid and ready, a small FIFO: every token once, in order (the model
    raises if the FIFO would overflow)."""
    rng = np.random.default_rng(3)
    m = LightingCycleModel(7, 2, settle=0, credits=3)
    taken, out = [], []
    for t in range(3000):
        ready = bool(rng.random() < 0.4)
        v, tok, _ = m.outputs(ready)
        if v and ready:
            out.append(tok)
        if m.clock(bool(rng.random() < 0.8), t, ready):
            taken.append(t)
    assert len(out) > 300 and out == taken[:len(out)]
    assert m.count <= 3


def test_cycle_model_settles_after_reset():
    """No pixel in the first STATE_SETTLE clocks, stalled or not; then the schedule."""
    m = LightingCycleModel(5, 2)
    assert m.settle == STATE_SETTLE == 9
    accepted = []
    for t in range(30):
        ready = t % 4 != 0  # stalls do not hold the settling back
        _, _, in_ready = m.outputs(ready)
        took = m.clock(True, t, ready)
        assert took == in_ready
        if took:
            accepted.append(t)
    assert accepted[:3] == [STATE_SETTLE, STATE_SETTLE + 2, STATE_SETTLE + 4]


@pytest.mark.parametrize("kwargs, message", [
    ({"light_channels": 3}, "light_channels must be one of"),
    ({"light_channels": 2.0}, "light_channels must be an int"),
    ({"vec_frac": 13}, "vec_frac must be in"),
    ({"vec_frac": 17}, "vec_frac must be in"),
    ({"norm_index_bits": 5}, "norm_index_bits must be in"),
])
def test_init_wrong_params(kwargs, message):
    with pytest.raises((ValueError, TypeError), match=message):
        Lighting(**kwargs)


def test_cycle_model_rejects():
    with pytest.raises(ValueError, match="rounds"):
        LightingCycleModel(3, 0)
    with pytest.raises(ValueError, match="settle"):
        LightingCycleModel(3, 1, settle=-1)
    with pytest.raises(ValueError, match="credits"):
        LightingCycleModel(3, 1, credits=0)


# ---------------------------------------------------------------------------------------
# RTL

def _count_multipliers(monkeypatch, dut):
    """Products written as ``pipe.mul`` (``registered_mul``), the only way a unit builds
    a MULT18X18D (``pipe.product`` of wide operands goes through it)."""
    count = [0]
    real_registered = hdl.pipeline.registered_mul

    def counting_registered(*args, **kwargs):
        count[0] += 1
        return real_registered(*args, **kwargs)

    monkeypatch.setattr(hdl.pipeline, "registered_mul", counting_registered)
    Fragment.get(dut, None)
    return count[0]


@pytest.mark.parametrize("channels", [1, 2, 4])
def test_rtl_multiplier_count(monkeypatch, channels):
    dut = Lighting(light_channels=channels)
    assert _count_multipliers(monkeypatch, dut) == dut.params.multiplier_count
    assert dut.params.multiplier_count == 23 + 33 * channels


def _check(dut, state, n, seed, **kw):
    p = dut.params
    inputs = _inputs(p, state, n, seed)
    res = run_lighting_check(dut, state, inputs, lighting_model(p, inputs, state),
                             seed=seed + 1, **kw)
    assert res.transfers_out == len(inputs["px"])
    return res


def test_rtl_cycle_exact_edge_state():
    """Three spot lights among eight (K = 6 at C = 2), saturation, n = 0 and 128,
    cone edges."""
    st = edge_state()
    assert rounds(st, 2) == 6
    res = _check(Lighting(), st, 300, 7)
    assert res.stalled_cycles > 50 and res.busy_cycles > 100


def test_rtl_cycle_exact_random_and_edges():
    """10,000 random fragments plus the edges at one pixel per clock (K = 1: a local
    and a directional light, one per channel): refused only while the schedule settles
    after reset and, a few clocks, while a run of stalls has filled the output FIFO."""
    sc = random_scene(np.random.default_rng(8), n_lights=2, n_spots=0, n_directional=1)
    st = lighting_state(sc, 1.0)
    assert rounds(st, 2) == 1
    res = _check(Lighting(), st, 10_000, 9)
    assert res.stalled_cycles > 100 and 0 < res.busy_cycles < 100


def test_rtl_cycle_exact_output_fifo_full():
    """K = 1 and an output ready one clock in five: the output FIFO fills, and the stage
    refuses pixels while OUTPUT_CREDITS are in it (clock-exact against the model)."""
    sc = random_scene(np.random.default_rng(8), n_lights=2, n_spots=0, n_directional=1)
    st = lighting_state(sc, 1.0)
    assert rounds(st, 2) == 1
    res = _check(Lighting(), st, 400, 11, p_valid=1.0, p_ready=0.2)
    assert res.busy_cycles > 1000


def test_rtl_cycle_exact_reflectance():
    st = lighting_state(random_scene(np.random.default_rng(9), lighting="reflectance"), 1.0)
    _check(Lighting(), st, 300, 10)


@pytest.mark.long
def test_rtl_cycle_exact_random_long():
    """10,000 random fragments plus the edges, 8 lights with 2 spot lights (K = 5)."""
    st = lighting_state(random_scene(np.random.default_rng(12)), 1.0)
    res = _check(Lighting(), st, 10_000, 13)
    assert res.stalled_cycles > 100


@pytest.mark.parametrize("kwargs", [{"light_channels": 1, "vec_frac": 14},
                                    {"light_channels": 4, "norm_index_bits": 7}])
def test_rtl_cycle_exact_other_params(kwargs):
    dut = Lighting(**kwargs)
    st = lighting_state(random_scene(np.random.default_rng(14), n_lights=5, n_spots=1), 1.0,
                        light_channels=dut.params.light_channels)
    _check(dut, st, 150, 15, p_valid=0.9, p_ready=0.5)


def test_latency_constant():
    assert Lighting.latency == LIGHTING_LATENCY == 52
