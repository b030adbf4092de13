# amaranth: UnusedElaboratable=no
# (the constructor tests build units they never elaborate)
import numpy as np
import pytest
from amaranth.hdl import unsigned

from hdl.arctan import ArctanRom
from hdl.sideband import RAM_MIN_LATENCY, Sideband
from model.arctan import ArctanParams, arctan_model, random_inputs
from tb.amaranth_sim import run_cycle_check


@pytest.mark.parametrize("ram", [False, True], ids=["registers", "ram"])
def test_side_data_stays_with_its_result_under_stalls(ram):
    dut = Sideband(ArctanRom(), unsigned(20), ram=ram)
    p = ArctanParams()
    rng = np.random.default_rng(5)
    a = random_inputs(p, rng, 3000)["a"]
    side = rng.integers(0, 1 << 20, len(a))
    out = arctan_model(p, {"a": a})
    inputs = {"unit.a": a, "side": side}
    expected = {"unit.y": out["y"], "unit.clamped": out["clamped"], "side": side}
    res = run_cycle_check(dut, inputs, expected, seed=6)
    assert res.transfers_out == len(a) and res.stalled_cycles > 100


def test_long_units_keep_their_side_data_in_ram():
    from hdl.reflect import ReflectedRay
    short, long_ = ArctanRom(), ReflectedRay()
    assert short.latency < RAM_MIN_LATENCY <= long_.latency
    assert not Sideband(short, unsigned(4)).ram
    assert Sideband(long_, unsigned(4)).ram
    with pytest.raises(ValueError, match="at least 3 clocks"):
        Sideband(_Latency(2), unsigned(4), ram=True)


class _Latency:
    """Just enough of a unit for Sideband's constructor to refuse it."""

    def __init__(self, latency):
        from amaranth.lib import stream
        self.latency = latency
        self.i = stream.Signature(unsigned(1)).flip().create()
        self.o = stream.Signature(unsigned(1)).create()
