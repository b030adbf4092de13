"""Cycle-by-cycle cross-check of a stream unit against its model, in Amaranth's simulator.

At every clock the harness predicts ``o.valid``, ``o.payload`` and ``i.ready`` from the
input and ready history (``model.pipeline.StallPipelineModel``, with the unit's
documented latency) and from the bit-exact model's results, and compares all three
with the design. Inputs follow the stream rules: ``i.valid`` is raised at random and,
once raised, held with a stable payload until accepted; ``o.ready`` is random.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from amaranth.sim import Simulator

from model.pipeline import StallPipelineModel
from tb.payload import pack, take, unpack

__all__ = ["CycleCheckResult", "StreamEnds", "run_cycle_check"]


class StreamEnds:
    """The per-clock checks of a stream test at a unit's two ends (``dut.i``, ``dut.o``),
    for a testbench that drives them at random. :meth:`ready` sets ``o.ready`` and
    returns ``i.ready``, asserting that ``i.ready`` does not follow ``o.ready`` in the
    same clock (a ready path cut by a register); :meth:`receive` asserts the stream rule
    on ``o`` (valid and payload held since a stall at the last edge) and collects the
    payloads ``o`` transfers in ``got``."""

    def __init__(self, dut):
        self.dut = dut
        self.got: list[int] = []
        self._held: int | None = None  # the payload stalled at the last edge

    def ready(self, ctx, ready: bool, message: str) -> bool:
        i, o = self.dut.i, self.dut.o
        ctx.set(o.ready, 0)
        r0 = ctx.get(i.ready)
        ctx.set(o.ready, 1)
        assert ctx.get(i.ready) == r0, message
        ctx.set(o.ready, ready)
        return bool(r0)

    def receive(self, ctx, ready: bool, message: str) -> None:
        """After :meth:`ready` in the same clock, before the tick."""
        valid, payload = ctx.get(self.dut.o.valid), ctx.get(self.dut.o.payload)
        if self._held is not None:
            assert valid and payload == self._held, message
        if valid and ready:
            self.got.append(payload)
        self._held = payload if valid and not ready else None


@dataclass
class CycleCheckResult:
    cycles: int
    transfers_in: int
    transfers_out: int
    stalled_cycles: int  # o.valid high while o.ready low
    busy_cycles: int = 0  # i.valid high while a busy model (one with busy()) refuses input


def run_cycle_check(dut, inputs: dict, expected: dict, *, seed: int = 0,
                    p_valid: float = 0.75, p_ready: float = 0.75,
                    vcd: str | None = None, after=None, model=None, ports=None,
                    clocks_per_vector: int = 1) -> CycleCheckResult:
    """Drive every vector of ``inputs`` through ``dut`` and check each clock.

    ``expected`` holds the model's output fields, one element per input vector.
    ``after(ctx)``, if given, is called once every result is in (to read memories, say).
    ``model``: the cycle model (default: the shared stall rule with ``dut.latency``); any
    object with ``outputs(out_ready)`` and ``clock(in_valid, token, out_ready)``, such as
    the lighting stage's. ``ports``: {member name: value} set once before the first clock
    (per-frame state). ``clocks_per_vector``: at most this many clocks per vector when
    never stalled (for the time limit).
    Raises ``AssertionError`` naming the clock and the vector at the first mismatch.
    """
    n = len(next(iter(inputs.values())))
    in_layout = dut.i.payload.shape()
    out_layout = dut.o.payload.shape()
    words = [pack(in_layout, inputs, k) for k in range(n)]
    rng = np.random.default_rng(seed)
    model = model if model is not None else StallPipelineModel(dut.latency)
    result = CycleCheckResult(0, 0, 0, 0)
    # Enough clocks for every vector even at the worst random rates, plus a margin.
    limit = (int(n * clocks_per_vector / max(min(p_valid, p_ready), 0.05) * 4) + 100
             + dut.latency)

    async def bench(ctx):
        for port, value in (ports or {}).items():
            ctx.set(getattr(dut, port), value)
        i_payload = dut.i.payload.as_value()
        o_payload = dut.o.payload.as_value()
        sent = received = 0
        holding = False
        while received < n:
            if result.cycles > limit:
                raise AssertionError(f"only {received} of {n} results after {limit} clocks")
            if not holding and sent < n and rng.random() < p_valid:
                holding = True
                ctx.set(i_payload, words[sent])
            in_valid = holding
            out_ready = bool(rng.random() < p_ready)
            ctx.set(dut.i.valid, in_valid)
            ctx.set(dut.o.ready, out_ready)

            want_valid, token, want_ready = model.outputs(out_ready)
            got_valid = ctx.get(dut.o.valid)
            got_ready = ctx.get(dut.i.ready)
            where = f"clock {result.cycles}"
            assert got_ready == want_ready, f"{where}: i.ready={got_ready}, model says {want_ready}"
            assert got_valid == want_valid, f"{where}: o.valid={got_valid}, model says {want_valid}"
            if in_valid and getattr(model, "busy", lambda: False)():
                result.busy_cycles += 1
            if want_valid:
                assert token == received, f"{where}: model order broken ({token} != {received})"
                got = unpack(out_layout, ctx.get(o_payload))
                want = take(expected, token)
                assert got == want, (
                    f"{where}: vector {token} input {take(inputs, token)}: "
                    f"output {got}, model {want}")
                if out_ready:
                    received += 1
                else:
                    result.stalled_cycles += 1
            accepted = model.clock(in_valid, sent if in_valid else None, out_ready)
            if accepted:
                sent += 1
                holding = False
            await ctx.tick()
            result.cycles += 1
        result.transfers_in = sent
        result.transfers_out = received
        if after is not None:
            after(ctx)

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(bench)
    if vcd:
        with sim.write_vcd(vcd):
            sim.run()
    else:
        sim.run()
    return result
