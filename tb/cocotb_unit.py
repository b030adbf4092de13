"""cocotb bench: one datapath unit's exported Verilog against its golden model.

Run by ``tests/test_cocotb.py`` through ``cocotb_tools.runner``; configured by the
environment: ``VISAPLUS_UNIT`` (unit name), ``VISAPLUS_PARAMS`` (JSON of width
parameters), ``VISAPLUS_VECTORS`` (random vectors after the edge vectors),
``VISAPLUS_SEED``, ``VISAPLUS_EXHAUSTIVE`` (1: the model's ``exhaustive_inputs``),
``VISAPLUS_RESULT`` (optional: a JSON file for the vector and clock counts and the
seconds from reset to the last check, written by ``tb/bench.py``'s runs).
"""

from __future__ import annotations

import json
import os
import random
import time

import cocotb
from amaranth.hdl import Fragment
from cocotb.clock import Clock
from cocotb.triggers import ClockCycles, FallingEdge, with_timeout

from tb.payload import pack, unpack
from tb.stream import CycleChecker, Scoreboard, StreamSink, StreamSource
from tb.units import component, model_fn, unit_vectors


@cocotb.test()
async def unit_matches_model(dut):
    unit = os.environ["VISAPLUS_UNIT"]
    params = json.loads(os.environ.get("VISAPLUS_PARAMS", "{}"))
    n = int(os.environ.get("VISAPLUS_VECTORS", "2000"))
    seed = int(os.environ.get("VISAPLUS_SEED", "1"))
    exhaustive = os.environ.get("VISAPLUS_EXHAUSTIVE", "0") == "1"
    design = component(unit, **params)
    Fragment.get(design, None)  # elaborated once, so it is a used Elaboratable
    p = design.params
    inputs = unit_vectors(unit, p, n, seed, exhaustive)
    expected = model_fn(unit)(p, inputs)
    count = len(next(iter(inputs.values())))
    in_words = [pack(design.input_layout, inputs, k) for k in range(count)]
    out_words = [pack(design.output_layout, expected, k) for k in range(count)]

    rng = random.Random(seed)
    clk = dut.clk
    cocotb.start_soon(Clock(clk, 10, unit="ns").start())
    dut.rst.value = 1
    dut.i__valid.value = 0
    dut.o__ready.value = 0
    await ClockCycles(clk, 3)
    await FallingEdge(clk)
    dut.rst.value = 0

    board = Scoreboard(out_words, describe=lambda w: unpack(design.output_layout, w))
    source = StreamSource(dut, clk, "i", rng, p_valid=0.75)
    sink = StreamSink(dut, clk, "o", rng, p_ready=0.75, on_word=board.check)
    checker = CycleChecker(dut, clk, design.latency)
    cocotb.start_soon(sink.run())
    cocotb.start_soon(checker.run())
    t0 = time.perf_counter()
    # 10 ns clock, about 1.6 clocks a vector at these rates: 40 ns a vector is ample
    await with_timeout(source.send(in_words), 40 * count + 1000, "ns")
    for _ in range(40 * design.latency + 100):
        if board.done:
            break
        await FallingEdge(clk)
    await ClockCycles(clk, 2 * design.latency)  # any extra result would show now

    seconds = time.perf_counter() - t0
    dut._log.info("%s: %d vectors, %d clocks, %d output stalls", unit, count,
                  checker.clocks, sink.stalls)
    if os.environ.get("VISAPLUS_RESULT"):  # for tb/bench.py
        with open(os.environ["VISAPLUS_RESULT"], "w") as f:
            json.dump({"vectors": count, "clocks": checker.clocks, "seconds": seconds}, f)
    assert not board.errors, "\n".join(board.errors)
    assert not checker.errors, "\n".join(checker.errors)
    assert board.done, f"only {board.matched} of {count} results arrived"
    assert sink.stalls > 0 or count < 50, "no backpressure was exercised"
