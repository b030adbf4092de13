# amaranth: UnusedElaboratable=no
# (test_state_ports_... builds components only to read their signatures)
"""Bounded model checks of the datapath units, the pipeline stages and the whole
pipeline (``tb/formal.py``, ``tb/formal_stages.py``), and of the harness.

``make formal`` (``python -m tb.formal --long``) runs every check, as does
``pytest -m "long or not long" tests/test_formal.py``; the default suite runs the ones
not marked ``long`` (the stream rules of every unit and stage and the cheaper
invariants). Each check leaves its files, and a counterexample VCD if it fails, in
``build/formal/<check>/``.
"""

import json
from pathlib import Path

import pytest
from amaranth.hdl import Module, Signal
from amaranth.lib import wiring

from hdl.arctan import ARCTAN_LATENCY
from tb.formal import (
    CONTROL_ARGS,
    STREAM_RULES,
    UNIT_CHECKS,
    BmcError,
    BmcFailure,
    _main,
    all_checks,
    check_bmc,
    fixed_latency,
    occupancy,
    ready_rule,
    reciprocal_flags,
    stall_rule,
    state_inputs,
    unit_latency,
)
from tb.formal_stages import STAGES, Exposed, depth_test_with, fifo_never_full, side_order, stage
from tb.units import UNITS, component

#: Checks without a reachable cover, and the seeded-bug test that shows each can fail.
SHOWN_TO_FAIL = {"visaplus.valid_held": "test_top_level_valid_held_reports_a_stage_bug",
                 "lighting.credits": "test_lighting_credits_reports_a_short_fifo"}


@pytest.mark.parametrize("check", [
    pytest.param(c, id=c.name, marks=[pytest.mark.long] if c.long else [])
    for c in all_checks()])
def test_bmc(check):
    res = check.run()  # raises BmcFailure, naming the property and the VCD, on a failure
    assert res.passed and res.depth == check.depth
    # every check covers an output it inspects (or names the check that does, or is an
    # induction whose guards lie beyond BMC and has a seeded bug it must report)
    assert (res.covers_reached or check.covered_by in {c.name for c in all_checks()}
            or check.name in SHOWN_TO_FAIL)
    assert res.proof == ("unbounded" if check.induction else "bounded")


def test_every_unit_has_its_stream_rules_and_invariants():
    for unit in UNITS:
        checks = [c for c in UNIT_CHECKS if c.unit == unit and not c.long]
        stream = {p for c in checks for p in c.properties if p in STREAM_RULES}
        assert stream == set(STREAM_RULES), unit
        assert any(not set(c.properties) <= set(STREAM_RULES) for c in checks), unit


def test_every_stage_and_the_top_level_are_checked():
    checks = all_checks()
    assert len({c.name for c in checks}) == len(checks)
    for name in (*STAGES, "fragment", "visaplus"):
        fast = [c for c in checks if c.unit == name and not c.long]
        assert fast, name
    for name in STAGES:  # the fixed-latency stages: every rule of the stall pipeline
        if name in ("rasterizer", "lighting"):
            continue
        props = {p for c in checks if c.unit == name and not c.long for p in c.properties}
        assert set(STREAM_RULES) <= props, name


def test_state_ports_are_held_and_memory_data_is_free():
    from hdl.arctan import ArctanRom
    from hdl.depth_framebuffer import DepthFramebuffer
    from hdl.lighting import Lighting
    from hdl.texture_sampler import TextureSampler

    paths = {p[0] for p, _ in state_inputs(TextureSampler())}
    assert paths == {"state"}  # not i, o, nor the banks' data
    lighting = {p[0] for p, _ in state_inputs(Lighting())}
    assert lighting == {"materials", "lights", "global_ambient", "mode"}
    assert not state_inputs(ArctanRom())
    assert not state_inputs(DepthFramebuffer())  # read data, write ports: no state


def test_json_report(tmp_path):
    out = tmp_path / "formal.json"
    assert _main(["arctan.stall_rule", "arctan.range", "--out", str(out),
                  "--dir", str(tmp_path)]) == 0
    rows = {r["name"]: r for r in json.loads(out.read_text())["checks"]}
    assert rows["arctan.stall_rule"]["proof"] == "induction"
    assert rows["arctan.stall_rule"]["induction_k"] == 2
    assert rows["arctan.range"]["proof"] == "bmc"
    for r in rows.values():
        assert r["status"] == "PASS" and r["unit"] == "arctan" and r["seconds"] > 0
        assert r["depth"] > 0 and r["properties"]


# --- the harness can fail: seeded bugs in wrappers around a real unit ------------------

class Broken(wiring.Component):
    """``unit`` passed through, with one bug: ``bug(m, self, unit)`` overrides a port."""

    def __init__(self, unit, bug):
        self.unit, self.bug = unit, bug
        self.latency, self.params = unit.latency, unit.params
        super().__init__(dict(unit.signature.members))

    def elaborate(self, platform):
        m = Module()
        m.submodules.unit = u = self.unit
        m.d.comb += [
            u.i.valid.eq(self.i.valid), u.i.payload.eq(self.i.payload),
            self.i.ready.eq(u.i.ready), u.o.ready.eq(self.o.ready),
            self.o.valid.eq(u.o.valid), self.o.payload.eq(u.o.payload),
        ]
        self.bug(m, self, u)  # a later comb assignment wins
        return m


def valid_forced_high(m, top, u):
    m.d.comb += top.o.valid.eq(1)


def payload_moves_while_stalled(m, top, u):
    # the payload's low bit flips at every clock, stalled or not
    toggle = Signal()
    m.d.sync += toggle.eq(~toggle)
    m.d.comb += top.o.payload.y.eq(u.o.payload.y ^ toggle)


def ready_ignores_stall(m, top, u):
    m.d.comb += top.i.ready.eq(1)


def one_clock_late(m, top, u):
    # valid arrives one clock after the payload: the latency is no longer the documented one
    late = Signal()
    with m.If(u.i.ready):
        m.d.sync += late.eq(u.o.valid)
    m.d.comb += top.o.valid.eq(late)


def shift_truncated(m, top, u):
    # the classic silent truncation: one bit too few for the reciprocal's shift
    narrow = Signal(len(u.o.payload.shift) - 1)
    m.d.comb += [narrow.eq(u.o.payload.shift), top.o.payload.shift.eq(narrow)]


@pytest.mark.parametrize("bug, unit, props, args, expect", [
    (valid_forced_high, "arctan", STREAM_RULES, (), "no_output_without_an_input"),
    (valid_forced_high, "phong", (occupancy,), CONTROL_ARGS, "no_output_without_an_input"),
    (payload_moves_while_stalled, "arctan", (stall_rule,), (),
     "o.payload_held_while_stalled"),
    (ready_ignores_stall, "arctan", (ready_rule,), (), "ready_rule"),
    (one_clock_late, "reflect", (fixed_latency,), CONTROL_ARGS, "fixed_latency"),
    (shift_truncated, "reciprocal", (reciprocal_flags,), (), "shift_==_bit_length(q)"),
])
def test_seeded_bug_is_reported(bug, unit, props, args, expect, tmp_path):
    with pytest.raises(BmcFailure) as info:
        check_bmc(lambda: Broken(component(unit), bug), props,
                  unit_latency(unit) + 4, name=f"seeded.{bug.__name__}",
                  workdir=tmp_path, smtbmc_args=args)
    res = info.value.result
    assert res.status == "FAIL"
    assert any(expect in f for f in res.failed), res.failed
    assert str(tmp_path / "cex.vcd") in str(info.value)
    vcd = Path(res.vcd).read_text()
    assert "$enddefinitions" in vcd and "i__valid" in vcd
    assert json.loads((tmp_path / "result.json").read_text())["status"] == "FAIL"
    # (the same units without the bug pass these properties in test_bmc)


def test_unreached_cover_fails(tmp_path):
    """A property guarded by a condition the depth never reaches is not a pass."""
    with pytest.raises(BmcFailure, match="cover_not_reached"):
        check_bmc(lambda: component("arctan"), (stall_rule,), 3, name="vacuous",
                  workdir=tmp_path)


def test_contradicting_assumptions_give_no_verdict(tmp_path):
    def impossible(b):
        b.assume(b.dut.i.valid, "valid")
        b.assume(~b.dut.i.valid, "not_valid")

    with pytest.raises(BmcError, match="assumptions contradict each other"):
        check_bmc(lambda: component("arctan"), (impossible, ready_rule), 4,
                  name="contradiction", workdir=tmp_path)


def test_failed_induction_is_not_an_unbounded_pass(tmp_path):
    """fixed_latency holds from reset but is not inductive (a stalled state can hold
    anything): the harness must not call it unbounded."""
    with pytest.raises(BmcFailure, match="induction_failed"):
        check_bmc(lambda: component("arctan"), (fixed_latency,), 8, induction=8,
                  name="not_inductive", workdir=tmp_path)


@pytest.mark.parametrize("kwargs, message", [
    ({"depth": 0}, "depth must be at least 1"),
    ({"reset": "high"}, "reset must be"),
    ({"memory": "flat"}, "memory must be"),
    ({"induction": 9}, "induction must be in"),
])
def test_check_bmc_wrong_arguments(kwargs, message, tmp_path):
    args = {"depth": 8, **kwargs}
    depth = args.pop("depth")
    with pytest.raises(ValueError, match=message):
        check_bmc(lambda: component("arctan"), (ready_rule,), depth, name="bad",
                  workdir=tmp_path, **args)


# --- the stage properties can fail -------------------------------------------------

def test_depth_test_needs_the_transparent_read_port(tmp_path):
    """Against a depth buffer whose read port is not transparent for the write (the
    plain read port), the second of two back-to-back fragments on one pixel is tested
    against the stale depth: the property must find that."""
    with pytest.raises(BmcFailure) as info:
        check_bmc(lambda: stage("depth_framebuffer"), (depth_test_with(transparent=False),),
                  8, name="seeded.depth_not_transparent", workdir=tmp_path, reset="low")
    assert any("passed_==_depth" in f for f in info.value.result.failed)


def test_shallow_side_fifo_is_reported(tmp_path):
    """A FragmentStage whose side FIFO is shallower than its unit's pipeline (arctan,
    latency ARCTAN_LATENCY, FIFO depth 2): the side data still leaves with its own fragment (a full
    FIFO holds the input back), but then the FIFO stalls the input, which the lighting
    stage's check rules out for its 64-deep FIFO."""
    from amaranth.hdl import unsigned

    from hdl.fragment import FragmentStage, layout_fields

    def shallow():
        unit = component("arctan")
        frag = {**layout_fields(unit.input_layout), "x": unsigned(12)}
        return Exposed(FragmentStage(unit, frag, fifo_depth=2), unit)

    depth = 2 * ARCTAN_LATENCY + 4  # far enough for three results through the 2-deep FIFO
    res = check_bmc(shallow, (side_order,), depth, name="seeded.shallow_fifo_order",
                    workdir=tmp_path / "order", smtbmc_args=CONTROL_ARGS)
    assert res.passed
    with pytest.raises(BmcFailure) as info:
        check_bmc(shallow, (fifo_never_full,), depth, name="seeded.shallow_fifo",
                  workdir=tmp_path / "full", smtbmc_args=CONTROL_ARGS)
    assert any("never_stalls" in f for f in info.value.result.failed)


class ValidDropsWhenStalled(wiring.Component):
    """A pipeline stage passed through, with one bug: its output valid drops after a
    clock in which it was stalled."""

    def __init__(self, inner):
        self.inner = inner
        super().__init__(dict(inner.signature.members))

    def elaborate(self, platform):
        m = Module()
        m.submodules.inner = s = self.inner
        wiring.connect(m, wiring.flipped(self.i), s.i)
        stalled = Signal()
        m.d.sync += stalled.eq(s.o.valid & ~self.o.ready)
        m.d.comb += [self.o.payload.eq(s.o.payload), s.o.ready.eq(self.o.ready),
                     self.o.valid.eq(s.o.valid & ~stalled)]
        return m


@pytest.mark.long
def test_top_level_valid_held_reports_a_stage_bug(tmp_path):
    """visaplus.valid_held (2-induction on the whole pipeline) with the blend stage,
    deep inside, dropping valid while stalled: no BMC of the base case can reach that
    stall, so it is the induction that must fail, naming the blend stage's stream."""
    import dataclasses

    from tb.formal_stages import _core

    def buggy():
        core = _core()
        core.stages["blend"] = ValidDropsWhenStalled(core.stages["blend"])
        return core

    check = next(c for c in all_checks() if c.name == "visaplus.valid_held")
    with pytest.raises(BmcFailure) as info:
        dataclasses.replace(check, name="seeded.top_valid_drops", make=buggy).run(tmp_path)
    failed = info.value.result.failed
    assert failed[0] == "induction_failed_at_k=2", failed
    assert any("stall_rule[blend]" in f for f in failed), failed


def test_lighting_credits_reports_a_short_fifo(tmp_path, monkeypatch):
    """lighting.credits (1-induction) with the output FIFO one word short of the
    credits: from a state where the invariant holds (the count at its limit, the FIFO
    full, a last round at the last stage) the write is refused, which the induction
    must report (no BMC here reaches a full FIFO)."""
    import dataclasses

    import hdl.credit_span
    from hdl.block_fifo import BlockFIFO

    def short(*, width, depth):
        return BlockFIFO(width=width, depth=depth - 1)

    monkeypatch.setattr(hdl.credit_span, "BlockFIFO", short)
    check = next(c for c in all_checks() if c.name == "lighting.credits")
    with pytest.raises(BmcFailure) as info:
        dataclasses.replace(check, name="seeded.short_fifo", cache=False).run(tmp_path)
    assert info.value.result.failed[0] == "induction_failed_at_k=1", info.value.result.failed


def test_credit_span_reports_a_short_fifo(tmp_path):
    """credit_span.credits with the FIFO one word short of the credits (6 words for 7):
    the write the FIFO refuses, 12 clocks from reset at the earliest (7 credits taken,
    4 clocks of line), must be reported by a BMC 16 deep (no induction)."""
    import dataclasses

    from tb.formal_stages import CreditSpanHarness

    check = next(c for c in all_checks() if c.name == "credit_span.credits")
    with pytest.raises(BmcFailure) as info:
        dataclasses.replace(check, name="seeded.short_span_fifo", depth=16, induction=0,
                            make=lambda **kw: CreditSpanHarness(fifo_depth=6)).run(tmp_path)
    assert not any("induction" in f for f in info.value.result.failed)
    assert any("never_refuses" in f for f in info.value.result.failed), \
        info.value.result.failed


def test_block_fifo_collision_is_reported(tmp_path):
    """block_fifo.no_collision's collision property alone, with the write pointer started one
    word ahead (a seeded bug): with 4 of the 5 words held, the pointers meet and a write
    and a read of one word are allowed; a BMC 12 deep must report it."""
    import dataclasses

    from tb.formal_stages import BlockFIFOHarness, block_fifo_no_collision

    check = next(c for c in all_checks() if c.name == "block_fifo.no_collision")

    with pytest.raises(BmcFailure) as info:
        dataclasses.replace(check, name="seeded.block_fifo_pointer", induction=0,
                            properties=(block_fifo_no_collision,),
                            make=lambda **kw: BlockFIFOHarness(produce_init=1, **kw)
                            ).run(tmp_path)
    assert any("never_reads" in f for f in info.value.result.failed), \
        info.value.result.failed
