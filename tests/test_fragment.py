# amaranth: UnusedElaboratable=no
# (components whose constructor raises are never elaborated, by design)
import numpy as np
import pytest
from amaranth.hdl import signed, unsigned

from hdl.arctan import ArctanRom
from hdl.fragment import FragmentStage
from model.arctan import ArctanParams, arctan_model
from model.fragment import fragment_stage
from tb.amaranth_sim import run_cycle_check

FRAGMENT = {"x": unsigned(12), "coord": signed(16), "keep": unsigned(7), "gone": unsigned(3)}


def test_stage_takes_renamed_fields_and_passes_the_rest():
    dut = FragmentStage(ArctanRom(), FRAGMENT, inputs={"a": "coord"},
                        outputs={"y": "coord"}, drop=["gone"])
    assert list(dut.out_fields) == ["x", "keep", "coord", "clamped"]
    rng = np.random.default_rng(7)
    n = 2000
    frag = {"x": rng.integers(0, 4096, n), "coord": rng.integers(-32768, 32768, n),
            "keep": rng.integers(0, 128, n), "gone": rng.integers(0, 8, n)}
    p = ArctanParams()
    want = fragment_stage(lambda d: arctan_model(p, d), frag, unit_inputs=["a"],
                          inputs={"a": "coord"}, outputs={"y": "coord"}, drop=["gone"])
    assert set(want) == set(dut.out_fields)
    res = run_cycle_check(dut, frag, want, seed=8)
    assert res.stalled_cycles > 50


def test_fifo_side_channel_gives_the_same_stream():
    dut = FragmentStage(ArctanRom(), FRAGMENT, inputs={"a": "coord"},
                        outputs={"y": "coord"}, drop=["gone"], fifo_depth=8)
    rng = np.random.default_rng(9)
    n = 2000
    frag = {"x": rng.integers(0, 4096, n), "coord": rng.integers(-32768, 32768, n),
            "keep": rng.integers(0, 128, n), "gone": rng.integers(0, 8, n)}
    p = ArctanParams()
    want = fragment_stage(lambda d: arctan_model(p, d), frag, unit_inputs=["a"],
                          inputs={"a": "coord"}, outputs={"y": "coord"}, drop=["gone"])
    # the FIFO adds no clock: same timing as the delay line
    res = run_cycle_check(dut, frag, want, seed=10)
    assert res.stalled_cycles > 50


def test_stage_names_missing_fields():
    with pytest.raises(ValueError, match=r"needs fragment fields \['a'\]"):
        FragmentStage(ArctanRom(), FRAGMENT)
    with pytest.raises(ValueError, match="cannot drop"):
        FragmentStage(ArctanRom(), FRAGMENT, inputs={"a": "coord"}, drop=["nope"])
