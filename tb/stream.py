"""cocotb verification components for the units' valid/ready streams.

Typed, small and shared by every bench: a source that drives ``i`` with random idle
clocks, a sink that drives random backpressure on ``o`` and collects what it accepts,
a cycle checker that predicts ``o.valid`` and ``i.ready`` every clock from the shared
stall rule (``model/pipeline.py``), and a scoreboard that compares accepted results,
in order, with the golden model.

Phases: every component changes its inputs just after the falling edge and samples
after ``ReadOnly`` of that same half-clock, so what it reads is what the next rising
edge will see (registers show their old value right at a rising edge on both Icarus
and Verilator, hence not sampling there).
"""

from __future__ import annotations

import random
from collections import deque
from dataclasses import dataclass, field

from cocotb.handle import SimHandleBase
from cocotb.triggers import FallingEdge, ReadOnly

from model.pipeline import StallPipelineModel

__all__ = ["CycleChecker", "Scoreboard", "StreamSink", "StreamSource"]


def _port(dut: SimHandleBase, stream: str, member: str):
    return getattr(dut, f"{stream}__{member}")


class StreamSource:
    """Sends payload words on stream ``name``: ``valid`` raised at random with
    probability ``p_valid``, then held with the same payload until accepted."""

    def __init__(self, dut, clk, name: str, rng: random.Random, p_valid: float):
        self.valid = _port(dut, name, "valid")
        self.ready = _port(dut, name, "ready")
        self.payload = _port(dut, name, "payload")
        self.clk, self.rng, self.p_valid = clk, rng, p_valid
        self.sent = 0

    async def send(self, words: list[int]) -> None:
        self.valid.value = 0
        for word in words:
            await FallingEdge(self.clk)
            while self.rng.random() >= self.p_valid:
                self.valid.value = 0
                await FallingEdge(self.clk)
            self.payload.value = word
            self.valid.value = 1
            while True:
                await ReadOnly()
                if int(self.ready.value):
                    break
                await FallingEdge(self.clk)
            self.sent += 1
        await FallingEdge(self.clk)
        self.valid.value = 0


class StreamSink:
    """Drives ``ready`` of stream ``name`` high with probability ``p_ready`` each clock
    and hands every accepted payload word to ``on_word``."""

    def __init__(self, dut, clk, name: str, rng: random.Random, p_ready: float, on_word):
        self.valid = _port(dut, name, "valid")
        self.ready = _port(dut, name, "ready")
        self.payload = _port(dut, name, "payload")
        self.clk, self.rng, self.p_ready, self.on_word = clk, rng, p_ready, on_word
        self.received = 0
        self.stalls = 0

    async def run(self) -> None:
        while True:
            await FallingEdge(self.clk)
            self.ready.value = int(self.rng.random() < self.p_ready)
            await ReadOnly()
            if int(self.valid.value):
                if int(self.ready.value):
                    self.received += 1
                    self.on_word(int(self.payload.value))
                else:
                    self.stalls += 1


@dataclass
class CycleChecker:
    """Checks ``o.valid`` and ``i.ready`` against the stall rule on every clock."""

    dut: SimHandleBase
    clk: SimHandleBase
    latency: int
    errors: list = field(default_factory=list)
    clocks: int = 0

    async def run(self) -> None:
        model = StallPipelineModel(self.latency)
        i_valid, i_ready = self.dut.i__valid, self.dut.i__ready
        o_valid, o_ready = self.dut.o__valid, self.dut.o__ready
        while True:
            await FallingEdge(self.clk)
            await ReadOnly()
            out_ready = int(o_ready.value)
            want_valid, _, want_ready = model.outputs(out_ready)
            got = (int(o_valid.value), int(i_ready.value))
            if got != (int(want_valid), int(want_ready)) and len(self.errors) < 10:
                self.errors.append(f"clock {self.clocks}: (o.valid, i.ready) = {got}, "
                                   f"stall rule says {(int(want_valid), int(want_ready))}")
            in_valid = int(i_valid.value)
            model.clock(in_valid, self.clocks if in_valid else None, out_ready)
            self.clocks += 1


class Scoreboard:
    """Compares received results, in order, with the expected ones."""

    def __init__(self, expected: list, describe=repr):
        self.expected = deque(expected)
        self.describe = describe
        self.matched = 0
        self.errors: list[str] = []

    def check(self, got) -> None:
        if not self.expected:
            self.errors.append(f"unexpected extra result {self.describe(got)}")
            return
        want = self.expected.popleft()
        if got != want and len(self.errors) < 10:
            self.errors.append(f"result {self.matched}: got {self.describe(got)}, "
                               f"model {self.describe(want)}")
        self.matched += 1

    @property
    def done(self) -> bool:
        return not self.expected
