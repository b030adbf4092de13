"""Carry side data alongside any unit that follows the shared stall rule.

A unit built on ``StallPipeline`` advances all its stages exactly when ``i.ready`` is
high (``i.ready`` is its enable), so a shift register of the same depth, advanced on
the same signal, keeps side data aligned with the unit's results at no cost in
handshakes. ``Sideband`` wraps a unit so that a pixel-pipeline stage can pass the
fragment fields it does not use straight through.
"""

from amaranth.hdl import Module, Signal
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

__all__ = ["Sideband"]


class Sideband(wiring.Component):
    """``unit`` with a ``side`` field added to both its input and output payloads.

    Parameters
    ----------
    unit : wiring.Component
        A unit with ``i``/``o`` streams, a ``latency`` attribute and the shared stall
        rule (``i.ready`` is its pipeline enable).
    side_shape : shape-like
        Shape of the side data.

    Members
    -------
    i : ``In(stream.Signature(StructLayout({"unit": <unit input>, "side": side_shape})))``
    o : ``Out(stream.Signature(StructLayout({"unit": <unit output>, "side": side_shape})))``

    Latency and throughput are the unit's.
    """

    def __init__(self, unit, side_shape):
        self.unit = unit
        self.latency = unit.latency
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
        for k in range(self.latency):
            stage = Signal.like(side, name=f"side_d{k + 1}")
            with m.If(unit.i.ready):
                m.d.sync += stage.eq(side)
            side = stage
        m.d.comb += self.o.payload.side.eq(side)
        return m
