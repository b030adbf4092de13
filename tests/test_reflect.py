# amaranth: UnusedElaboratable=no
# (components whose constructor raises are never elaborated, by design)
import numpy as np
import pytest

from hdl.reflect import ReflectedRay
from model.formats import DSP_OPERAND_BITS
from model.reflect import (
    INPUT_FIELDS,
    ReflectParams,
    accuracy,
    corner_grid,
    edge_inputs,
    operand_limbs,
    random_inputs,
    reflect_exact,
    reflect_model,
    reflect_reference,
)
from tb.amaranth_sim import run_cycle_check

P = ReflectParams()


def _cat(*parts):
    return {k: np.concatenate([q[k] for q in parts]) for k in INPUT_FIELDS}


def _rounded(x: int, s: int) -> int:
    """x / 2**s to nearest, ties away from zero, in Python ints (independent of the model)."""
    if s == 0:
        return x
    mag = (abs(x) + (1 << (s - 1))) >> s
    return -mag if x < 0 else mag


def _python_int_reference(p: ReflectParams, inputs: dict) -> dict:
    """Equation 3-6, component by component, in Python ints, then the block scaling."""
    out = {k: [] for k in ("rx", "ry", "rz", "exp", "zero")}
    for j in range(len(inputs["nx"])):
        nx, ny, nz, ex, ey, ez = (int(inputs[k][j]) for k in INPUT_FIELDS)
        r = (ex * (nx * nx - ny * ny - nz * nz) + 2 * nx * (ey * ny + ez * nz),
             ey * (-nx * nx + ny * ny - nz * nz) + 2 * ny * (ex * nx + ez * nz),
             ez * (-nx * nx - ny * ny + nz * nz) + 2 * nz * (ex * nx + ey * ny))
        s = max(0, max(abs(c) for c in r).bit_length() - (p.out_width - 2))
        for k, c in zip(("rx", "ry", "rz"), r, strict=True):
            out[k].append(_rounded(c, s))
        out["exp"].append(s)
        out["zero"].append(int(r == (0, 0, 0)))
    return {k: np.array(v, dtype=np.int64) for k, v in out.items()}


def _assert_equal(got: dict, want: dict):
    for k in want:
        np.testing.assert_array_equal(got[k], want[k], err_msg=k)


# (a) accuracy against the exact / float64 reference


def test_model_accuracy_million_vectors():
    """>= 1e6 vectors: each component within half an output ulp; the angle within the
    bound that half an ulp per component allows; every exponent up to the largest."""
    report = accuracy()
    assert report["inputs"] >= 1_000_000
    assert report["max_err_ulp"] == 0.5  # ties occur, and nothing is worse
    assert 0.2 < report["mean_err_ulp"] < 0.3
    assert report["max_angle_deg"] <= report["angle_bound_deg"] < 1.6e-3
    assert report["mean_angle_deg"] < 5e-4
    assert report["exp_range"] == [0, P.max_exp] == [0, 32]
    assert report["output_range_used"] <= 0.5
    assert report["min_major_scaled"] >= 1 << (P.out_width - 3)
    assert report["multiplier_count"] == 18


def test_model_accuracy_other_width():
    p = ReflectParams(width=10, out_width=12)
    report = accuracy(p, n=200_000)
    assert report["max_err_ulp"] <= 0.5
    assert report["max_angle_deg"] <= report["angle_bound_deg"]
    assert report["exp_range"][1] == p.max_exp


def test_reference_is_exact_r():
    """The float64 reference is the exact integer R (every intermediate < 2**53)."""
    inputs = _cat(corner_grid(P), random_inputs(P, np.random.default_rng(5), 50_000))
    ref = reflect_reference(P, inputs)
    exact = np.stack(reflect_exact(P, inputs), axis=-1)
    np.testing.assert_array_equal(ref, exact.astype(np.float64))
    np.testing.assert_array_equal(ref.astype(np.int64), exact)


@pytest.mark.long
def test_model_exhaustive_width_4():
    """Every (N, E) pair at width 4 (2**24): equation 3-6 in numpy, own rounding."""
    p = ReflectParams(width=4, out_width=8)
    for chunk in range(16):
        c = np.arange(chunk << 20, (chunk + 1) << 20, dtype=np.int64)
        inputs = {k: ((c >> (4 * j)) & 7) - ((c >> (4 * j)) & 8) for j, k in
                  enumerate(INPUT_FIELDS)}
        nx, ny, nz, ex, ey, ez = (inputs[k] for k in INPUT_FIELDS)
        r = np.stack([ex * (nx * nx - ny * ny - nz * nz) + 2 * nx * (ey * ny + ez * nz),
                      ey * (-nx * nx + ny * ny - nz * nz) + 2 * ny * (ex * nx + ez * nz),
                      ez * (-nx * nx - ny * ny + nz * nz) + 2 * nz * (ex * nx + ey * ny)])
        a = np.abs(r).max(axis=0)
        assert a.max() < 1 << 12
        s = np.zeros_like(a)
        for k in range(6, 12):
            s = np.where(a >= 1 << k, k - 5, s)
        half = np.where(s > 0, (np.int64(1) << s) >> 1, 0)
        want = np.sign(r) * ((np.abs(r) + half) // (np.int64(1) << s))
        out = reflect_model(p, inputs)
        for j, k in enumerate(("rx", "ry", "rz")):
            np.testing.assert_array_equal(out[k], want[j])
        np.testing.assert_array_equal(out["exp"], s)
        np.testing.assert_array_equal(out["zero"], a == 0)


# (b) model properties


def test_model_matches_python_int_equation_3_6():
    rng = np.random.default_rng(11)
    grid = corner_grid(P)
    pick = rng.choice(len(grid["nx"]), 5000, replace=False)
    inputs = _cat(edge_inputs(P), {k: v[pick] for k, v in grid.items()},
                  random_inputs(P, rng, 20_000))
    _assert_equal(reflect_model(P, inputs), _python_int_reference(P, inputs))


@pytest.mark.parametrize("width, out_width", [(4, 8), (9, 10), (17, 18), (17, 8)])
def test_model_matches_python_int_other_widths(width, out_width):
    p = ReflectParams(width=width, out_width=out_width)
    inputs = _cat(edge_inputs(p), random_inputs(p, np.random.default_rng(width), 5000))
    _assert_equal(reflect_model(p, inputs), _python_int_reference(p, inputs))


@pytest.mark.parametrize("width, out_width", [(16, 18), (4, 8), (17, 18), (17, 8), (12, 14)])
def test_model_output_ranges_and_flags(width, out_width):
    p = ReflectParams(width=width, out_width=out_width)
    inputs = _cat(corner_grid(p), random_inputs(p, np.random.default_rng(7), 100_000))
    out = reflect_model(p, inputs)
    r = np.stack([out[k] for k in ("rx", "ry", "rz")])
    major = np.abs(r).max(axis=0)
    assert major.max() == 1 << (out_width - 2)  # reached, and never more
    scaled = out["exp"] > 0
    assert major[scaled].min() >= 1 << (out_width - 3)
    assert out["exp"].min() == 0 and out["exp"].max() == p.max_exp < 1 << p.exp_bits
    n0 = (inputs["nx"] == 0) & (inputs["ny"] == 0) & (inputs["nz"] == 0)
    e0 = (inputs["ex"] == 0) & (inputs["ey"] == 0) & (inputs["ez"] == 0)
    np.testing.assert_array_equal(out["zero"] == 1, n0 | e0)
    assert np.all(r[:, n0 | e0] == 0) and np.all(out["exp"][n0 | e0] == 0)
    assert np.all(major[~(n0 | e0)] > 0)


def test_exact_width_bound_reached():
    """|R_i| < 2**(3w) always (3w+1 signed bits), and 2**(3w-1) is exceeded: the
    registered widths are tight. The extreme: N all most negative, E = (max, min, min)."""
    for width in (4, 10, 16, 17):
        p = ReflectParams(width=width)
        grid = corner_grid(p)
        mags = np.abs(np.stack(reflect_exact(p, grid)))
        assert mags.max() < 1 << p.mag_bits
        assert mags.max() >= 1 << (p.mag_bits - 1)
        mn, mx = p.input_format.min_code, p.input_format.max_code
        rx = reflect_exact(p, {"nx": [mn], "ny": [mn], "nz": [mn],
                               "ex": [mx], "ey": [mn], "ez": [mn]})[0]
        assert int(rx[0]) == mn * mn * (4 * mn - mx) == -int(mags.max())


def test_edge_results():
    mn, mx = P.input_format.min_code, P.input_format.max_code

    def one(n, e):
        out = reflect_model(P, dict(zip(INPUT_FIELDS, ([v] for v in n + e), strict=True)))
        return tuple(int(out[k][0]) for k in ("rx", "ry", "rz", "exp", "zero"))

    assert one((0, 0, 0), (mx, mn, 1)) == (0, 0, 0, 0, 1)
    assert one((mn, mn, mn), (0, 0, 0)) == (0, 0, 0, 0, 1)
    assert one((1, 0, 0), (1, 0, 0)) == (1, 0, 0, 0, 0)  # E along N: R = |N|^2 E
    assert one((1, 0, 0), (0, 1, 0)) == (0, -1, 0, 0, 0)  # E perpendicular: R = -E
    assert one((-1, -1, -1), (1, -1, 1)) == (-1, 5, -1, 0, 0)  # 2N(-1) - 3E
    # N parallel to E at full scale: R = |N|^2 E = -3 * 2**45 (1, 1, 1), 47 bits -> exp 31
    assert one((mn, mn, mn), (mn, mn, mn)) == (-3 * 2**14, -3 * 2**14, -3 * 2**14, 31, 0)
    # the largest |R_x| = 2**30 (5 * 2**15 - 1); R_y = R_z = 2**30 * 32766: ties
    # 8191.5 -> 8192, away from zero
    assert one((mn, mn, mn), (mx, mn, mn)) == (-40960, 8192, 8192, 32, 0)
    # perpendicular, single axes: R = -|N|^2 E = (0, 0, -mx**3), 45 bits -> exp 29
    assert one((mx, 0, 0), (0, 0, mx)) == (0, 0, -65530, 29, 0)


def test_symmetry_bit_exact():
    """R(-N, E) == R(N, E) and R(N, -E) == -R(N, E), exactly (symmetric rounding)."""
    rng = np.random.default_rng(13)
    mx = P.input_format.max_code
    inputs = _cat(corner_grid(P), random_inputs(P, rng, 100_000))
    inputs = {k: np.clip(v, -mx, mx) for k, v in inputs.items()}  # -min does not fit
    base = reflect_model(P, inputs)
    neg_n = reflect_model(P, {k: -v if k[0] == "n" else v for k, v in inputs.items()})
    neg_e = reflect_model(P, {k: -v if k[0] == "e" else v for k, v in inputs.items()})
    _assert_equal(neg_n, base)
    for k in ("rx", "ry", "rz"):
        np.testing.assert_array_equal(neg_e[k], -base[k])
    np.testing.assert_array_equal(neg_e["exp"], base["exp"])
    np.testing.assert_array_equal(neg_e["zero"], base["zero"])


def test_scale_free():
    """Doubling N quadruples R, doubling E doubles it: the same mantissas, exp + 2 / + 1
    (when the scaled result is not exact, i.e. exp > 0 already)."""
    half = {k: v >> 1 for k, v in random_inputs(P, np.random.default_rng(17), 20_000).items()}
    base = reflect_model(P, half)
    n2 = reflect_model(P, {k: v * 2 if k[0] == "n" else v for k, v in half.items()})
    e2 = reflect_model(P, {k: v * 2 if k[0] == "e" else v for k, v in half.items()})
    keep = base["exp"] > 0
    for k in ("rx", "ry", "rz"):
        np.testing.assert_array_equal(n2[k][keep], base[k][keep])
        np.testing.assert_array_equal(e2[k][keep], base[k][keep])
    np.testing.assert_array_equal(n2["exp"][keep], base["exp"][keep] + 2)
    np.testing.assert_array_equal(e2["exp"][keep], base["exp"][keep] + 1)


@pytest.mark.parametrize("width", range(4, 18))
def test_limbs_recombine_exactly(width):
    """Every limb of N.E and N.N fits a DSP operand, and the limbs rebuild the value."""
    p = ReflectParams(width=width)
    lim = 3 << (2 * width - 2)  # |N.E| and N.N at most 3 * 2**(2w-2)
    for bits, signed, values in ((p.d_bits, True, (-lim, -lim + 1, -1, 0, 1, lim)),
                                 (p.nn_bits, False, (0, 1, lim - 1, lim))):
        limbs = operand_limbs(bits, signed)
        assert all(b <= DSP_OPERAND_BITS for _, b, _ in limbs)
        assert sum(b for _, b, _ in limbs) == bits
        for v in values:
            total = 0
            for lsb, b, sg in limbs:
                part = (v >> lsb) & ((1 << b) - 1)
                if sg and part >> (b - 1):
                    part -= 1 << b
                total += part << lsb
            assert total == v


def test_model_rejects_out_of_range_input():
    inputs = {k: np.array([0]) for k in INPUT_FIELDS}
    with pytest.raises(ValueError, match="ey has codes"):
        reflect_model(P, {**inputs, "ey": np.array([1 << 15])})
    with pytest.raises(ValueError, match="nx has codes"):
        reflect_model(P, {**inputs, "nx": np.array([-(1 << 15) - 1])})


# (c) parameter validation


@pytest.mark.parametrize("kwargs, message", [
    ({"width": 3}, "width must be in"),
    ({"width": 18}, "width must be in"),
    ({"width": 16.0}, "width must be an int"),
    ({"width": True}, "width must be an int"),
    ({"out_width": 7}, "out_width must be in"),
    ({"out_width": 19}, "out_width must be in"),
    ({"out_width": "18"}, "out_width must be an int"),
])
def test_init_wrong_params(kwargs, message):
    with pytest.raises((ValueError, TypeError), match=message):
        ReflectedRay(**kwargs)


def test_init_wrong_limbs():
    with pytest.raises(ValueError, match="more than two limbs"):
        operand_limbs(36, True)


# (d) RTL, cycle-exact against the model


def test_rtl_cycle_exact_random_and_edges():
    dut = ReflectedRay()
    p = dut.params
    inputs = _cat(edge_inputs(p), random_inputs(p, np.random.default_rng(1), 10_000))
    res = run_cycle_check(dut, inputs, reflect_model(p, inputs), seed=2)
    assert res.transfers_out == len(inputs["nx"])
    assert res.stalled_cycles > 100


@pytest.mark.parametrize("kwargs", [{"width": 9, "out_width": 10},
                                    {"width": 17, "out_width": 18},
                                    {"width": 8, "out_width": 12}])
def test_rtl_cycle_exact_other_widths(kwargs):
    dut = ReflectedRay(**kwargs)
    p = dut.params
    inputs = _cat(edge_inputs(p), random_inputs(p, np.random.default_rng(3), 1500))
    res = run_cycle_check(dut, inputs, reflect_model(p, inputs), seed=4,
                          p_valid=0.9, p_ready=0.5)
    assert res.transfers_out == len(inputs["nx"])


@pytest.mark.long
def test_rtl_cycle_exact_long():
    dut = ReflectedRay()
    p = dut.params
    inputs = _cat(corner_grid(p), random_inputs(p, np.random.default_rng(21), 100_000))
    run_cycle_check(dut, inputs, reflect_model(p, inputs), seed=22)
