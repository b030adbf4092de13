"""cocotb bench: one frame through the exported ``VisaPlusSim`` (Icarus or Verilator).

Reads the frame program (``tb/frame.py``) from the ``.npz`` file named by
``VISAPLUS_FRAME``, loads the maps, sets the state, streams the setup records, waits
for the pipeline to drain, scans the frame buffer out and writes the words and clock
counts to ``VISAPLUS_RESULT`` (``.npz``). Progress goes to the log every
``VISAPLUS_PROGRESS`` records.
"""

from __future__ import annotations

import os
import time

import cocotb
import numpy as np
from cocotb.clock import Clock
from cocotb.triggers import ClockCycles, FallingEdge, ReadOnly


@cocotb.test()
async def frame(dut):
    prog = np.load(os.environ["VISAPLUS_FRAME"], allow_pickle=False)
    every = int(os.environ.get("VISAPLUS_PROGRESS", "0"))
    clk = dut.clk
    cocotb.start_soon(Clock(clk, 10, unit="ns").start())
    dut.rst.value = 1
    dut.i__valid.value = 0
    dut.load__valid.value = 0
    dut.dump.value = 0
    dut.pixels__ready.value = 0
    for name, value in zip(prog["state_names"], prog["state_values"], strict=True):
        getattr(dut, str(name)).value = int(value)
    dut.background.value = int(prog["background"])
    await ClockCycles(clk, 3)
    await FallingEdge(clk)
    dut.rst.value = 0
    t0 = time.perf_counter()

    loads = prog["loads"]
    words = [int(m) | (int(a) << 5) | (int(d) << 25) for m, a, d in loads]
    dut.load__valid.value = 1
    for w in words:
        dut.load__payload.value = w
        await FallingEdge(clk)
    dut.load__valid.value = 0
    t_load = time.perf_counter()

    records = [int(x, 16) for x in prog["records"]]
    clocks = 0
    for k, rec in enumerate(records):
        dut.i__payload.value = rec
        dut.i__valid.value = 1
        while True:
            await ReadOnly()
            ready = int(dut.i__ready.value)
            await FallingEdge(clk)
            clocks += 1
            if ready:
                break
        if every and k % every == 0:
            dut._log.info("record %d of %d, clock %d", k, len(records), clocks)
    dut.i__valid.value = 0
    while True:
        await ReadOnly()
        if not int(dut.busy.value):
            break
        await FallingEdge(clk)
        clocks += 1
    fragments, passed = int(dut.fragments.value), int(dut.passed.value)
    t_render = time.perf_counter()
    await FallingEdge(clk)
    dut.dump.value = 1
    await FallingEdge(clk)
    dut.dump.value = 0
    dut.pixels__ready.value = 1
    pixels = int(prog["pixels"])
    out = []
    while len(out) < pixels:
        await ReadOnly()
        if int(dut.pixels__valid.value):
            out.append(int(dut.pixels__payload.value))
        await FallingEdge(clk)
    t_dump = time.perf_counter()
    np.savez(os.environ["VISAPLUS_RESULT"], words=np.array(out, dtype=np.int64),
             render_clocks=clocks, load_clocks=len(words), fragments=fragments, passed=passed,
             seconds_load=t_load - t0, seconds_render=t_render - t_load,
             seconds_dump=t_dump - t_render)
    dut._log.info("frame: %d records, %d fragments, %d clocks", len(records), fragments, clocks)
