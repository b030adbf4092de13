# amaranth: UnusedElaboratable=no
# (components whose constructor raises are never elaborated, by design)
import numpy as np
import pytest
from amaranth.lib import data

from hdl.blend import BLEND_LATENCY, Blend
from hdl.lighting import MATERIAL_LAYOUT
from model.blend import (
    ENVIRONMENT_MODES,
    INPUT_FIELDS,
    OUTPUT_FIELDS,
    STATE_FIELDS,
    TEXTURE_MODES,
    BlendParams,
    accuracy,
    blend_model,
    blend_reference,
    blend_y,
    edge_inputs,
    example_state,
    random_inputs,
)
from model.lighting import (
    MATERIAL_FIELDS,
    MATERIALS,
    lighting_state,
    random_scene,
    state_records,
)
from tb.amaranth_sim import run_cycle_check

ONE_R = 1 << 11  # reflectivity 1.0


def records(state) -> list[dict]:
    """The ``materials`` port value for a blend state: full material records (the
    fields this unit does not read are 0)."""
    recs = [{k: ([0] * n if n > 1 else 0) for k, (_, n) in MATERIAL_FIELDS.items()}
            for _ in range(MATERIALS)]
    for i, rec in enumerate(recs):
        for k in STATE_FIELDS:
            rec[k] = int(state["materials"][k][i])
    return recs


def random_state(rng) -> dict:
    """Random reflectivities (a quarter 0 or 1.0) and random modes for the 8 materials,
    in random order, every mode combination at least once."""
    refl = rng.integers(0, ONE_R + 1, MATERIALS)
    refl = np.where(rng.random(MATERIALS) < 0.25, rng.choice([0, ONE_R], MATERIALS), refl)
    combo = rng.permutation(np.concatenate([np.arange(4), rng.integers(0, 4, MATERIALS - 4)]))
    return {"materials": {"reflectivity": refl, "texture_mode": combo & 1,
                          "environment_mode": combo >> 1}}


def mode_state(texture_mode: int, environment_mode: int, rng) -> dict:
    """Every material in one mode combination, reflectivities 0, 1.0 and random."""
    refl = np.concatenate([[0, ONE_R], rng.integers(0, ONE_R + 1, MATERIALS - 2)])
    return {"materials": {"reflectivity": refl,
                          "texture_mode": np.full(MATERIALS, texture_mode),
                          "environment_mode": np.full(MATERIALS, environment_mode)}}


def fragments(rows) -> dict:
    """Grey fragments from (base, spec, t, c, e, material) rows."""
    v = {k: np.zeros(len(rows), dtype=np.int64) for k in INPUT_FIELDS}
    for i, (b, s, t, c, e, mat) in enumerate(rows):
        for ch in "rgb":
            v[f"base_{ch}"][i], v[f"spec_{ch}"][i], v[f"t{ch}"][i] = b, s, t
            v[f"c{ch}"][i], v[f"e{ch}"][i] = c, e
        v["material"][i] = mat
    return v


@pytest.fixture(scope="module")
def report():
    return accuracy()


def test_model_correctly_rounded(report):
    """Exact arithmetic and one rounding: within half an ulp and correctly rounded at
    every one of 6,068,520 fragments (exhaustive slices in all four mode combinations,
    every reflectivity in both environment modes, random)."""
    assert report["inputs"] == 6_068_520
    assert report["max_err_ulp"] <= 0.5 + 1e-9
    assert report["correctly_rounded_share"] == 1.0
    assert report["multiplier_count"] == 18 == BlendParams().multiplier_count
    assert len(report["multipliers"]) == 6
    assert 0.05 < report["saturated_share"] < 0.6
    assert {"texture_mode (state)", "environment_mode (state)"} <= set(report["worst_input"])


@pytest.mark.parametrize("frac, multipliers", [(6, 15), (16, 21)])
def test_model_correctly_rounded_other_widths(frac, multipliers):
    r = accuracy(BlendParams(color_frac=frac), n=1 << 16)
    assert r["max_err_ulp"] <= 0.5 + 1e-9 and r["correctly_rounded_share"] == 1.0
    assert r["multiplier_count"] == multipliers


@pytest.mark.parametrize("texture_mode", [0, 1])
@pytest.mark.parametrize("environment_mode", [0, 1])
def test_model_against_float64_every_mode(texture_mode, environment_mode):
    """Each mode combination alone: within half an ulp of the float64 value, and the
    rounding is round-half-up of the exact Y (ties included)."""
    p = BlendParams()
    rng = np.random.default_rng(10 + 2 * texture_mode + environment_mode)
    st = mode_state(texture_mode, environment_mode, rng)
    v = random_inputs(p, rng, 200_000)
    e = {k: np.concatenate([a, edge_inputs(p)[k]]) for k, a in v.items()}
    out = blend_model(p, e, st)
    got = np.stack([out[k] for k in OUTPUT_FIELDS], axis=-1)
    ref = blend_reference(p, e, st)
    assert np.abs(got - ref).max() <= 0.5 + 1e-9
    y = np.stack(blend_y(p, e, st), axis=-1)
    K = p.shift
    assert np.array_equal(got, np.minimum((y + (1 << (K - 1))) // (1 << K), 255))
    assert 0 < np.mean(got == 255) < 1 and np.mean(got == 0) < 0.5


def test_model_by_hand():
    p = BlendParams()
    one = 1 << p.color_frac
    top = p.color_format.max_code
    # material: (texture_mode, environment_mode, reflectivity)
    mats = [(0, 0, 0), (0, 0, ONE_R), (0, 0, ONE_R // 2), (1, 0, 0),
            (0, 1, ONE_R), (0, 1, ONE_R // 2), (1, 1, ONE_R // 2), (1, 1, ONE_R // 4)]
    st = {"materials": {k: np.array([m[i] for m in mats]) for i, k in enumerate(
        ("texture_mode", "environment_mode", "reflectivity"))}}
    rows = [  # base, spec, t, c, e, material -> out
        # modulate, add
        (one, 0, 255, one, 0, 0, 255),       # white
        (0, one >> 1, 0, 0, 0, 0, 128),      # 127.5: tie, upwards
        (one, 0, 128, one, 0, 0, 128),       # 128/255
        (0, 0, 0, 0, 255, 1, 255),           # reflectivity 1.0, white environment
        (0, 0, 0, 0, 200, 2, 100),           # reflectivity 0.5
        (0, 0, 0, 0, 255, 0, 0),             # reflectivity 0
        (2 * one - 1, 0, 255, one, 0, 0, 255),  # saturates
        (2 * one - 1, 0, 128, one // 2, 0, 0, 128),  # 1.9995 x 128/255 x 0.5 = 127.97/255
        (one, 0, 100, one, 200, 2, 200),     # add: 100 + 0.5 x 200
        # decal: T C (+ spec), base ignored
        (0, 0, 255, one, 0, 3, 255),         # base 0 still shows the texture
        (one, 0, 100, one, 0, 3, 100),
        (top, 0, 100, one // 2, 0, 3, 50),   # T C = 100/255 x 0.5
        (0, one >> 1, 100, one, 0, 3, 228),  # 100 + 127.5 = 227.5 -> 228
        (top, 0, 1, one >> 1, 0, 3, 1),      # 0.5: tie, upwards
        # mix: (1 - r) lit + r Env
        (top, top, 255, top, 77, 4, 77),     # a perfect mirror shows only Env
        (0, 0, 0, 0, 200, 4, 200),
        (one, 0, 255, one, 0, 5, 128),       # 0.5 x 255 = 127.5 -> 128
        (one, 0, 255, one, 255, 5, 255),     # 127.5 + 127.5
        (one, 0, 100, one, 200, 5, 150),     # (100 + 200) / 2
        (3 * one // 2, 0, 255, one, 0, 5, 191),  # lit 1.5 unclamped: 0.75 -> 191.25
        (0, 0, 0, 0, 1, 5, 1),               # 0.5 e = 0.5: tie, upwards
        # decal and mix
        (top, 0, 255, one, 0, 6, 128),       # 0.5 T, base ignored: 127.5 -> 128
        (0, 0, 200, one, 100, 7, 175),       # 0.75 x 200 + 0.25 x 100
    ]
    out = blend_model(p, fragments([r[:-1] for r in rows]), st)
    assert out["red"].tolist() == [r[-1] for r in rows]
    assert out["green"].tolist() == out["blue"].tolist() == out["red"].tolist()


def test_model_mode_relations():
    """decal equals modulate at base 1.0; mix equals add at reflectivity 0; mix at
    reflectivity 1.0 is Env; add is never darker than mix; channels independent."""
    p = BlendParams()
    rng = np.random.default_rng(3)
    v = random_inputs(p, rng, 50_000)

    def run(tm, em, refl, inputs=v):
        st = {"materials": {"reflectivity": np.full(MATERIALS, refl),
                            "texture_mode": np.full(MATERIALS, tm),
                            "environment_mode": np.full(MATERIALS, em)}}
        return np.stack([blend_model(p, inputs, st)[k] for k in OUTPUT_FIELDS], axis=-1)

    unit_base = {**v, **{f"base_{c}": np.full(v["tr"].size, 1 << p.color_frac) for c in "rgb"}}
    for em in (0, 1):
        assert np.array_equal(run(1, em, 700), run(0, em, 700, unit_base))
        assert not np.array_equal(run(1, em, 700), run(0, em, 700))
    for tm in (0, 1):
        assert np.array_equal(run(tm, 1, 0), run(tm, 0, 0))
        env = np.stack([v[k] for k in ("er", "eg", "eb")], axis=-1)
        assert np.array_equal(run(tm, 1, ONE_R), env)
        for refl in (1, 1000, ONE_R):
            assert np.all(run(tm, 0, refl) >= run(tm, 1, refl))
    bumped = {**v, "spec_g": np.minimum(v["spec_g"] + 7, p.color_format.max_code),
              "tr": np.minimum(v["tr"] + 1, 255)}
    for tm in (0, 1):
        for em in (0, 1):
            a, b = run(tm, em, 900), run(tm, em, 900, bumped)
            assert np.array_equal(a[:, 2], b[:, 2])
            assert np.all(b[:, :2] >= a[:, :2])


def test_state_from_lighting_state():
    """The lighting state carries the blend fields: reflectivity (0 without an
    environment map) and the two modes, from the scene's material names."""
    scene = random_scene(np.random.default_rng(1))
    names = list(scene.materials)
    for i, name in enumerate(names):
        scene.materials[name].texture_mode = TEXTURE_MODES[i % 2]
        scene.materials[name].environment_mode = ENVIRONMENT_MODES[(i // 2) % 2]
    st = lighting_state(scene, 1.0)
    m = st["materials"]
    assert m["reflectivity"][0] == 0 and m["reflectivity"][1] > 0  # odd: environment map
    assert m["texture_mode"].tolist() == [0, 1] * 4
    assert m["environment_mode"].tolist() == [0, 0, 1, 1] * 2
    v = edge_inputs(BlendParams())
    blend_model(BlendParams(), v, st)
    scene.materials[names[2]].texture_mode = "replace"
    with pytest.raises(ValueError, match="material 'm2' texture_mode 'replace'"):
        lighting_state(scene, 1.0)
    scene.materials[names[2]].texture_mode = "decal"
    scene.materials[names[5]].environment_mode = "blend"
    with pytest.raises(ValueError, match="material 'm5' environment_mode 'blend'"):
        lighting_state(scene, 1.0)


@pytest.mark.parametrize("texture_mode", TEXTURE_MODES)
@pytest.mark.parametrize("environment_mode", ENVIRONMENT_MODES)
def test_reference_renderer_modes(texture_mode, environment_mode):
    """model/reference.py blends in the same modes: a textured, lit, reflective plane
    seen from above (N.L = 1, spec = 0.1: shininess 0) is the closed-form colour; "mix"
    without an environment map is the lit colour (the reflectivity is unused)."""
    from model import meshes
    from model.reference import render_reference
    from model.scene import Camera, CubeMap, Light, Material, Scene

    t, env = np.array([200, 100, 50]), np.array([10, 200, 30])
    md, r = np.array([0.5, 0.6, 0.7]), 0.4
    mat = Material(ambient=np.zeros(3), diffuse=md, specular=np.full(3, 0.1), texture="t",
                   environment="c", reflectivity=r, texture_mode=texture_mode,
                   environment_mode=environment_mode)
    cam = Camera(eye=np.array([0.0, 5, 0]), target=np.zeros(3), up=np.array([0.0, 0, -1]),
                 fov_y_deg=60.0)
    s = Scene(camera=cam, width=16, height=16, meshes=[meshes.plane(20, 2, material="m")],
              materials={"m": mat}, lights=[Light(position=np.array([0.0, 1, 0, 0]))],
              global_ambient=np.zeros(3), textures={"t": np.full((4, 4, 3), t, np.uint8)},
              cube_maps={"c": CubeMap(np.full((6, 4, 4, 3), env, np.uint8))})
    img, mask = render_reference(s)
    tex = (1.0 if texture_mode == "decal" else md) * t / 255
    lit = tex + 0.1
    keep = 1 - r if environment_mode == "mix" else 1.0
    assert mask.all()
    assert np.abs(img - np.clip(keep * lit + r * env / 255, 0, 1)).max() < 1e-12
    mat.environment = None
    img, _ = render_reference(s)
    assert np.abs(img - np.clip(lit, 0, 1)).max() < 1e-12


def test_model_rejects_bad_input_and_state():
    p = BlendParams()
    v = edge_inputs(p)
    bad = {**v, "tr": v["tr"] + 256}
    with pytest.raises(ValueError, match="tr has codes"):
        blend_model(p, bad, example_state())
    for field, code in (("reflectivity", 1 << 12), ("texture_mode", 2),
                        ("environment_mode", -1)):
        st = example_state()
        st["materials"][field][3] = code
        with pytest.raises(ValueError, match=f"{field} has codes"):
            blend_model(p, v, st)
    st = example_state()
    st["materials"]["reflectivity"][3] = ONE_R + 1  # legal COLOR code, but above 1.0
    with pytest.raises(ValueError, match="reflectivity has codes above 2048"):
        blend_model(p, v, st)
    st = example_state()
    st["materials"]["texture_mode"] = np.zeros(7, dtype=np.int64)
    with pytest.raises(ValueError, match="texture_mode has shape"):
        blend_model(p, v, st)


@pytest.mark.parametrize("kwargs, message", [
    ({"color_frac": 5}, "color_frac must be in"),
    ({"color_frac": 17}, "color_frac must be in"),
    ({"color_frac": 11.0}, "color_frac must be an int"),
])
def test_init_wrong_params(kwargs, message):
    with pytest.raises((ValueError, TypeError), match=message):
        Blend(**kwargs)


def test_state_port_takes_the_mode_fields():
    dut = Blend()
    layout = dut.materials.shape()
    assert isinstance(layout, data.ArrayLayout) and layout.length == MATERIALS
    assert layout.elem_shape is MATERIAL_LAYOUT
    members = dict(MATERIAL_LAYOUT.members)
    assert members["texture_mode"].width == members["environment_mode"].width == 1
    assert members["reflectivity"].width == 12


def _run(dut, n, seed, state=None, **kw):
    p = dut.params
    st = state if state is not None else random_state(np.random.default_rng(seed))
    edges = edge_inputs(p)
    rnd = random_inputs(p, np.random.default_rng(seed), n)
    inputs = {k: np.concatenate([edges[k], rnd[k]]) for k in INPUT_FIELDS}
    res = run_cycle_check(dut, inputs, blend_model(p, inputs, st), seed=seed + 1,
                          ports={"materials": records(st)}, **kw)
    assert res.transfers_out == len(inputs["tr"])
    return res


def test_rtl_cycle_exact_random_and_edges():
    """Random materials with random modes (and reflectivities 0 and 1.0)."""
    st = random_state(np.random.default_rng(1))
    combos = set(zip(st["materials"]["texture_mode"].tolist(),
                     st["materials"]["environment_mode"].tolist(), strict=True))
    assert len(combos) == 4  # every mode combination is exercised
    res = _run(Blend(), 10_000, 1, st)
    assert res.stalled_cycles > 100


def test_rtl_cycle_exact_example_state():
    """The fixed mode combinations of example_state (materials 0-3) and its edges."""
    _run(Blend(), 1000, 2, example_state(np.random.default_rng(2)))


def test_rtl_state_from_scene():
    """The materials port driven by a real lighting state (state_records) with modes."""
    scene = random_scene(np.random.default_rng(4))
    for i, mat in enumerate(scene.materials.values()):
        mat.texture_mode = TEXTURE_MODES[i % 2]
        mat.environment_mode = ENVIRONMENT_MODES[i // 4]
    st = lighting_state(scene, 1.0)
    dut = Blend()
    p = dut.params
    inputs = random_inputs(p, np.random.default_rng(4), 600)
    run_cycle_check(dut, inputs, blend_model(p, inputs, st), seed=5,
                    ports={"materials": state_records(st)["materials"]})


@pytest.mark.parametrize("frac", [6, 16])
def test_rtl_cycle_exact_other_widths(frac):
    _run(Blend(color_frac=frac), 1500, 3, p_valid=0.9, p_ready=0.5)


def test_latency_and_outputs():
    assert Blend.latency == Blend().latency == BLEND_LATENCY == 12
    # a limb of 5 to 7 bits is an adder tree of three clocks, a MULT18X18D takes two
    assert [Blend(color_frac=f).product_stages for f in (6, 8, 11, 14, 16)] == [
        (3, 2, 3), (2, 2, 2), (2, 3, 2), (2, 2, 3), (2, 2, 2)]
    assert tuple(Blend().output_layout.members) == OUTPUT_FIELDS
