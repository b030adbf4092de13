import numpy as np
from amaranth.hdl import unsigned

from hdl.arctan import ArctanRom
from hdl.sideband import Sideband
from model.arctan import ArctanParams, arctan_model, random_inputs
from tb.amaranth_sim import run_cycle_check


def test_side_data_stays_with_its_result_under_stalls():
    dut = Sideband(ArctanRom(), unsigned(20))
    p = ArctanParams()
    rng = np.random.default_rng(5)
    a = random_inputs(p, rng, 3000)["a"]
    side = rng.integers(0, 1 << 20, len(a))
    out = arctan_model(p, {"a": a})
    inputs = {"unit.a": a, "side": side}
    expected = {"unit.y": out["y"], "unit.clamped": out["clamped"], "side": side}
    res = run_cycle_check(dut, inputs, expected, seed=6)
    assert res.transfers_out == len(a) and res.stalled_cycles > 100
