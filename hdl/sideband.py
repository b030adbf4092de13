"""Carry side data alongside any unit that follows the shared stall rule.

A unit built on ``StallPipeline`` advances all its stages exactly when ``i.ready`` is
high (``i.ready`` is its enable), so a shift register of the same depth, advanced on
the same signal, keeps side data aligned with the unit's results at no cost in
handshakes. ``Sideband`` wraps a unit so that a pixel-pipeline stage can pass the
fragment fields it does not use straight through.

A stage carries 50 to 320 bits of such fields for up to 31 clocks, which as
registers took more flip-flops than the datapaths (37,931 in the whole pipeline at
the default widths). From ``RAM_MIN_LATENCY`` clocks on the delay line is
:func:`hdl.ecp5.registered_delay` instead: the same values on every enabled clock
from power-up, in one DP16KD per 18 bits on ECP5.
"""

from amaranth.hdl import Module, Signal
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from hdl.ecp5 import DELAY_RAM_MIN_CYCLES, registered_delay

__all__ = ["RAM_MIN_LATENCY", "Sideband"]

#: The unit latency from which ``Sideband`` keeps its side data in block RAM: below
#: it a DP16KD per 18 bits would save fewer than 144 flip-flops.
RAM_MIN_LATENCY = 8
assert RAM_MIN_LATENCY >= DELAY_RAM_MIN_CYCLES


class Sideband(wiring.Component):
    """``unit`` with a ``side`` field added to both its input and output payloads.

    Parameters
    ----------
    unit : wiring.Component
        A unit with ``i``/``o`` streams, a ``latency`` attribute and the shared stall
        rule (``i.ready`` is its pipeline enable).
    side_shape : shape-like
        Shape of the side data.
    ram : bool, optional
        Carry it in :func:`hdl.ecp5.registered_delay` (block RAM) rather than a chain
        of registers; default: from a latency of ``RAM_MIN_LATENCY``. The side data
        leaving is the same at every clock from power-up either way; after a reset
        in mid-run the RAM's is stale while the valid bits are clear.

    Members
    -------
    i : ``In(stream.Signature(StructLayout({"unit": <unit input>, "side": side_shape})))``
    o : ``Out(stream.Signature(StructLayout({"unit": <unit output>, "side": side_shape})))``

    Latency and throughput are the unit's.
    """

    def __init__(self, unit, side_shape, *, ram=None):
        self.unit = unit
        self.latency = unit.latency
        self.ram = self.latency >= RAM_MIN_LATENCY if ram is None else ram
        if self.ram and self.latency < DELAY_RAM_MIN_CYCLES:
            raise ValueError(f"a side RAM delays by at least {DELAY_RAM_MIN_CYCLES} clocks, "
                             f"not {self.latency}")
        in_shape = unit.i.payload.shape()
        out_shape = unit.o.payload.shape()
        super().__init__({
            "i": In(stream.Signature(data.StructLayout({"unit": in_shape,
                                                         "side": side_shape}))),
            "o": Out(stream.Signature(data.StructLayout({"unit": out_shape,
                                                          "side": side_shape}))),
        })

    def elaborate(self, platform):
        m = Module()
        m.submodules.unit = unit = self.unit
        m.d.comb += [
            unit.i.valid.eq(self.i.valid),
            unit.i.payload.eq(self.i.payload.unit),
            self.i.ready.eq(unit.i.ready),
            self.o.valid.eq(unit.o.valid),
            self.o.payload.unit.eq(unit.o.payload),
            unit.o.ready.eq(self.o.ready),
        ]
        side = self.i.payload.side
        if self.ram:
            side = registered_delay(m, side, self.latency, en=unit.i.ready, name="side_ram",
                                    platform=platform)
        else:
            for k in range(self.latency):
                stage = Signal.like(side, name=f"side_d{k + 1}")
                with m.If(unit.i.ready):
                    m.d.sync += stage.eq(side)
                side = stage
        m.d.comb += self.o.payload.side.eq(side)
        return m
