# amaranth: UnusedElaboratable=no
# (components whose constructor raises are never elaborated, by design)
import itertools

import numpy as np
import pytest

from hdl.cube_face import CUBE_FACE_LATENCY, CubeFaceSelector
from model.cube_face import (
    FACE_TABLE,
    CubeFaceParams,
    accuracy,
    cube_face_model,
    cube_face_reference,
    edge_inputs,
    pair_vectors,
    random_inputs,
)
from model.formats import round_shift
from model.reciprocal import reciprocal_model
from tb.amaranth_sim import run_cycle_check

AXES = ("vx", "vy", "vz")

#: A non-default set whose reciprocal (K = 7) is high enough, for some |ma|, that
#: |ma| * mant rounds to 2**C + 1 at C = 16: the clamp is exercised there.
CLAMPING = {"in_width": 12, "coord_frac": 16, "recip_index_bits": 7}


def vectors(*triples):
    arr = np.array(triples, dtype=np.int64).reshape(-1, 3)
    return {a: arr[:, k] for k, a in enumerate(AXES)}


def concat(*dicts):
    return {a: np.concatenate([d[a] for d in dicts]) for a in AXES}


def opengl_direct(x, y, z):
    """One vector, straight from the OpenGL table in float64: (face, s, t)."""
    ax, ay, az = abs(x), abs(y), abs(z)
    if az >= ax and az >= ay:
        face, sc, tc, ma = (4, x, -y, az) if z >= 0 else (5, -x, -y, az)
    elif ay >= ax:
        face, sc, tc, ma = (2, x, z, ay) if y >= 0 else (3, x, -z, ay)
    else:
        face, sc, tc, ma = (0, -z, -y, ax) if x >= 0 else (1, z, -y, ax)
    if ma == 0:
        return face, 0.0, 0.0
    return face, float(sc) / float(ma), float(tc) / float(ma)


# (a) accuracy against exact division


def test_model_accuracy_structured():
    """> 10^7 coordinates (every |ma| of the top binade, every small |ma| with every
    minor, random): at most 1 ulp of S1.14 against exact minor/|ma|, in integers."""
    report = accuracy()
    assert report["coordinates"] >= 10_000_000
    assert report["max_err_ulp"] <= 1.0
    assert report["max_err_ulp"] < 0.6  # measured 0.562: rounding + a little reciprocal
    assert report["mean_err_ulp"] < 0.26
    for part in report["by_domain"].values():
        assert part["max_err_ulp"] <= 1.0
    assert report["correctly_rounded_share"] > 0.98
    # the worst case reproduces
    p = CubeFaceParams()
    worst = {a: np.array([v]) for a, v in report["worst_input"].items()}
    out = cube_face_model(p, worst)
    wc = report["worst_coordinate"]
    code = int(out[wc["field"]][0])
    assert code == wc["code"]
    err = abs(code * wc["ma"] - (wc["minor"] << p.coord_frac)) / wc["ma"]
    assert err == pytest.approx(report["max_err_ulp"])


def exhaustive_max_err_ulp(p: CubeFaceParams) -> float:
    """Max error over every (minor, |ma|) pair, minor in [-|ma|, |ma|], as s and t."""
    rng = np.random.default_rng(0)
    top = 1 << (p.in_width - 1)
    worst = 0.0
    bounds = np.unique(np.linspace(1, top + 1, 65).astype(np.int64))
    for lo, hi in itertools.pairwise(bounds):
        mags = np.arange(lo, hi)
        ma = np.repeat(mags, 2 * mags + 1)
        start = np.repeat(np.cumsum(2 * mags + 1) - (2 * mags + 1), 2 * mags + 1)
        minor = np.arange(ma.size) - start - ma
        vec = pair_vectors(p, minor, minor, ma, rng)
        out = cube_face_model(p, vec)
        sc = np.where(vec["vz"] < 0, -vec["vx"], vec["vx"])
        for code, exact in ((out["s"], sc), (out["t"], -vec["vy"])):
            err = np.abs(code * ma - (exact << p.coord_frac)) / ma
            worst = max(worst, float(err.max()))
    return worst


def test_model_accuracy_exhaustive_narrow():
    """in_width 11: every |ma| <= 1024 with every minor, so the domain is exhaustive."""
    p = CubeFaceParams(in_width=11)
    report = accuracy(p, n_random=10)
    assert report["by_domain"]["|ma| <= 1024, every minor"]["coordinates"] >= 2 * sum(
        2 * m + 1 for m in range(1, 1025))
    assert report["max_err_ulp"] <= 1.0
    assert exhaustive_max_err_ulp(p) == pytest.approx(report["max_err_ulp"])


@pytest.mark.long
def test_model_accuracy_exhaustive_14_bits():
    """in_width 14: all 67 million (minor, |ma|) pairs."""
    assert exhaustive_max_err_ulp(CubeFaceParams(in_width=14)) <= 1.0


@pytest.mark.parametrize("kwargs", [{"in_width": 8}, {"in_width": 12},
                                    {"in_width": 10, "coord_frac": 8},
                                    {"coord_frac": 16}])
def test_model_accuracy_other_widths(kwargs):
    report = accuracy(CubeFaceParams(**kwargs), n_random=200_000)
    assert report["max_err_ulp"] <= 1.0


def test_model_matches_direct_opengl_table():
    """Face equal and coordinates within 1 ulp of a scalar float64 OpenGL table."""
    p = CubeFaceParams()
    rng = np.random.default_rng(5)
    inputs = concat(random_inputs(p, rng, 20_000), edge_inputs(p))
    out = cube_face_model(p, inputs)
    ref = cube_face_reference(p, inputs)
    ulp = p.coord_format.ulp
    direct = [opengl_direct(int(x), int(y), int(z))
              for x, y, z in zip(inputs["vx"], inputs["vy"], inputs["vz"], strict=True)]
    face = np.array([d[0] for d in direct])
    s = np.array([d[1] for d in direct])
    t = np.array([d[2] for d in direct])
    np.testing.assert_array_equal(out["face"], face)
    np.testing.assert_array_equal(ref["face"], face)
    np.testing.assert_array_equal(ref["s"], s)
    np.testing.assert_array_equal(ref["t"], t)
    assert np.abs(out["s"] * ulp - s).max() <= ulp
    assert np.abs(out["t"] * ulp - t).max() <= ulp


# (b) properties


def test_model_tie_rule():
    """z beats y beats x on every constructed tie, any signs, the most negative too."""
    p = CubeFaceParams()
    rng = np.random.default_rng(6)
    n = 5000
    top = 1 << (p.in_width - 1)
    big = rng.integers(1, top + 1, n)
    small = rng.integers(0, big)  # strictly smaller
    big = np.where(rng.random(n) < 0.1, top, big)

    def signed(mag):  # random signs; 2^(w-1) only fits as -2^(w-1)
        return np.where((mag == top) | (rng.random(n) < 0.5), -mag, mag)

    cases = [  # (x, y, z, winning axis)
        (big, big, big, 2), (big, big, small, 1), (big, small, big, 2),
        (small, big, big, 2), (big, small, small, 0), (small, big, small, 1),
        (small, small, big, 2),
    ]
    for mx, my, mz, axis in cases:
        x, y, z = signed(mx), signed(my), signed(mz)
        out = cube_face_model(p, {"vx": x, "vy": y, "vz": z})
        major = (x, y, z)[axis]
        np.testing.assert_array_equal(out["face"], 2 * axis + (major < 0))


def test_model_coordinates_bounded_and_zero_flag():
    """|s|, |t| <= 1.0 always; ``zero`` only for the zero vector."""
    # in_width 4: the 8-entry reciprocal table is biased low, so even 4/4 is below 1.0
    for kwargs, reaches_one in (({}, True), (CLAMPING, True),
                                ({"in_width": 4, "coord_frac": 16}, False)):
        p = CubeFaceParams(**kwargs)
        inputs = concat(edge_inputs(p), random_inputs(p, np.random.default_rng(7), 50_000))
        out = cube_face_model(p, inputs)
        one = 1 << p.coord_frac
        assert np.abs(out["s"]).max() <= one and np.abs(out["t"]).max() <= one
        assert (np.abs(out["s"]).max() == one) == reaches_one
        is_zero = (inputs["vx"] == 0) & (inputs["vy"] == 0) & (inputs["vz"] == 0)
        assert is_zero.any()
        np.testing.assert_array_equal(out["zero"], is_zero.astype(np.int64))


def test_model_symmetry_bit_exact():
    """Negating both minors negates (s, t); negating the major flips the face and
    negates exactly the coordinates whose table sign differs between the two faces."""
    p = CubeFaceParams()
    lo = -(1 << (p.in_width - 1))
    inputs = concat(edge_inputs(p), random_inputs(p, np.random.default_rng(8), 50_000))
    keep = np.all([inputs[a] != lo for a in AXES], axis=0)
    keep &= np.any([inputs[a] != 0 for a in AXES], axis=0)
    inputs = {a: inputs[a][keep] for a in AXES}
    out = cube_face_model(p, inputs)
    major = out["face"] // 2
    n = major.size
    idx = np.arange(n)
    comps = np.stack([inputs[a] for a in AXES])
    neg_minor = -comps
    neg_minor[major, idx] = comps[major, idx]
    flipped = cube_face_model(p, {a: neg_minor[k] for k, a in enumerate(AXES)})
    np.testing.assert_array_equal(flipped["face"], out["face"])
    np.testing.assert_array_equal(flipped["s"], -out["s"])
    np.testing.assert_array_equal(flipped["t"], -out["t"])
    assert np.count_nonzero(out["s"]) > n // 2  # the check is not vacuous

    neg_major = comps.copy()
    neg_major[major, idx] = -comps[major, idx]
    other = cube_face_model(p, {a: neg_major[k] for k, a in enumerate(AXES)})
    np.testing.assert_array_equal(other["face"], out["face"] ^ 1)
    s_flip = np.array([row[2] for row in FACE_TABLE])
    t_flip = np.array([row[4] for row in FACE_TABLE])
    s_sign = np.where(s_flip[out["face"]] == s_flip[out["face"] ^ 1], 1, -1)
    t_sign = np.where(t_flip[out["face"]] == t_flip[out["face"] ^ 1], 1, -1)
    np.testing.assert_array_equal(other["s"], s_sign * out["s"])
    np.testing.assert_array_equal(other["t"], t_sign * out["t"])
    # X and Z flip s, Y flips t (+X (-rz,-ry) / -X (+rz,-ry), +Y (+rx,+rz) / -Y (+rx,-rz))
    assert s_flip.tolist() == [True, False, False, False, False, True]
    assert t_flip.tolist() == [True, True, False, True, True, True]


def test_model_edge_results():
    p = CubeFaceParams()

    def nearest(num, den):  # num/den in S1.C, ties away from zero, exactly
        mag = (2 * abs(num) * one + den) // (2 * den)
        return -mag if num < 0 else mag

    w, one = p.in_width, 1 << p.coord_frac
    top, lo = (1 << (w - 1)) - 1, -(1 << (w - 1))
    cases = [  # (x, y, z), face, s, t, zero
        ((0, 0, 0), 4, 0, 0, 1),
        ((top, 0, 0), 0, 0, 0, 0), ((lo, 0, 0), 1, 0, 0, 0), ((-1, 0, 0), 1, 0, 0, 0),
        ((0, top, 0), 2, 0, 0, 0), ((0, lo, 0), 3, 0, 0, 0),
        ((0, 0, top), 4, 0, 0, 0), ((0, 0, lo), 5, 0, 0, 0), ((0, 0, -1), 5, 0, 0, 0),
        ((1, 0, 0), 0, 0, 0, 0),
        ((-1, 1, 1), 4, -one, -one, 0),  # +Z: (rx, -ry)
        ((lo, lo, lo), 5, one, one, 0),  # -Z: (-rx, -ry)
        ((lo, lo, 0), 3, -one, 0, 0),  # -Y: (rx, -rz), the one -1.0 with |ma| = 2^(w-1)
        ((top, top, -top), 5, -one, -one, 0),
        ((top, -top, 5), 3, one, nearest(-5, top), 0),  # -Y: (rx, -rz), tie y over x
        ((lo, 3, lo + 1), 1, nearest(lo + 1, -lo), nearest(-3, -lo), 0),  # -X: (rz, -ry)
        ((top - 1, 0, top), 4, nearest(top - 1, top), 0, 0),  # minor = major - 1
        ((1, -2, 3), 4, nearest(1, 3), nearest(2, 3), 0),
        ((-7, 100, -3), 2, nearest(-7, 100), nearest(-3, 100), 0),  # +Y: (rx, rz)
        ((9, -11, 10), 3, nearest(9, 11), nearest(-10, 11), 0),
        ((12, 5, -6), 0, nearest(6, 12), nearest(-5, 12), 0),  # +X: (-rz, -ry)
    ]
    for (x, y, z), face, s, t, zero in cases:
        out = cube_face_model(p, vectors((x, y, z)))
        got = (int(out["face"][0]), int(out["s"][0]), int(out["t"][0]), int(out["zero"][0]))
        assert got == (face, s, t, zero), f"{(x, y, z)}: {got}"


def test_model_rounding_shift_always_positive():
    """F + shift - C >= F - C >= 1 for every |ma| in [1, 2^(w-1)]."""
    for kwargs in ({}, {"coord_frac": 16}, CLAMPING, {"in_width": 4, "coord_frac": 16}):
        p = CubeFaceParams(**kwargs)
        ma = np.arange(1, (1 << (p.in_width - 1)) + 1)
        rec = reciprocal_model(p.recip, {"q": ma})
        k = p.recip_frac + rec["shift"] - p.coord_frac
        assert k.min() >= p.min_shift == p.recip_frac - p.coord_frac >= 1
        assert k.max() <= p.max_shift
    # at the defaults 1/1 is exactly 1.0 (shift 0): the bound is reached
    assert k_default_at_one() == CubeFaceParams().min_shift


def k_default_at_one():
    p = CubeFaceParams()
    rec = reciprocal_model(p.recip, {"q": np.array([1])})
    assert rec["mant"][0] == 1 << p.recip_frac
    return int(p.recip_frac + rec["shift"][0] - p.coord_frac)


def test_model_clamp_saturates_to_one():
    """Where |ma| * mant rounds above 1.0, the output is exactly +-1.0."""
    p = CubeFaceParams(**CLAMPING)
    one = 1 << p.coord_frac
    ma = np.arange(1, (1 << (p.in_width - 1)) + 1)
    rec = reciprocal_model(p.recip, {"q": ma})
    unclamped = round_shift(ma * rec["mant"], p.recip_frac + rec["shift"] - p.coord_frac)
    over = ma[unclamped > one]
    assert over.size > 0
    out = cube_face_model(p, {"vx": over, "vy": -over, "vz": over})  # +Z: (rx, -ry)
    assert out["s"].tolist() == [one] * over.size
    assert out["t"].tolist() == [one] * over.size
    out = cube_face_model(p, {"vx": -over, "vy": over, "vz": over})
    assert out["s"].tolist() == [-one] * over.size


def test_model_rejects_out_of_range_input():
    p = CubeFaceParams()
    with pytest.raises(ValueError, match="vx has codes"):
        cube_face_model(p, vectors((1 << 17, 0, 0)))
    with pytest.raises(ValueError, match="vz has codes"):
        cube_face_model(p, vectors((0, 0, -(1 << 17) - 1)))


# (c) parameter validation


@pytest.mark.parametrize("kwargs, message", [
    ({"in_width": 3}, "in_width must be in"),
    ({"in_width": 19}, "in_width must be in"),
    ({"in_width": 18.0}, "in_width must be an int"),
    ({"coord_frac": 3}, "coord_frac must be in"),
    ({"coord_frac": 17}, "coord_frac must be in"),
    ({"coord_frac": True}, "coord_frac must be an int"),
    ({"recip_frac": 14}, "recip_frac must be in"),
    ({"recip_frac": 18}, "recip_frac must be in"),
    ({"recip_index_bits": 0}, "recip_index_bits must be in"),
    ({"recip_index_bits": 18}, "recip_index_bits must be in"),
    ({"in_width": 8, "recip_index_bits": 8}, "recip_index_bits must be in"),
    ({"recip_index_bits": 9.0}, "recip_index_bits must be an int"),
    ({"recip_guard_bits": 1}, "recip_guard_bits must be in"),
    ({"recip_guard_bits": 9}, "recip_guard_bits must be in"),
    ({"recip_guard_bits": "5"}, "recip_guard_bits must be an int"),
    ({"recip_index_bits": 2, "recip_guard_bits": 5}, "DSP limit"),
    ({"recip_index_bits": 13}, "reciprocal table does not fit"),
])
def test_init_wrong_params(kwargs, message):
    with pytest.raises((ValueError, TypeError), match=message):
        CubeFaceSelector(**kwargs)


def test_default_params_build_at_every_width():
    for w in range(4, 19):
        p = CubeFaceParams(in_width=w)
        assert p.recip_index_bits == min(9, w - 1)
        assert p.recip.c1_bits <= 18 and p.recip.width == w
    assert CubeFaceParams().recip_guard_bits == 5
    assert CubeFaceSelector.latency == CUBE_FACE_LATENCY == 14  # an instance must be used


# (d) RTL against the model, cycle by cycle


def test_rtl_cycle_exact_random_and_edges():
    dut = CubeFaceSelector()
    p = dut.params
    inputs = concat(edge_inputs(p), random_inputs(p, np.random.default_rng(1), 10_000))
    res = run_cycle_check(dut, inputs, cube_face_model(p, inputs), seed=2)
    assert res.transfers_out == len(inputs["vx"])
    assert res.stalled_cycles > 100


@pytest.mark.parametrize("kwargs", [{"in_width": 10, "coord_frac": 8}, CLAMPING])
def test_rtl_cycle_exact_other_widths(kwargs):
    dut = CubeFaceSelector(**kwargs)
    p = dut.params
    # the vectors (ma, -ma, ma) for every |ma| of the top binade reach s = t = 1.0
    top = 1 << (p.in_width - 1)
    ma = np.arange(top // 2, top)
    inputs = concat(edge_inputs(p), random_inputs(p, np.random.default_rng(3), 1500),
                    {"vx": ma, "vy": -ma, "vz": ma})
    expected = cube_face_model(p, inputs)
    res = run_cycle_check(dut, inputs, expected, seed=4, p_valid=0.9, p_ready=0.5)
    assert res.transfers_out == len(inputs["vx"])
