"""Skid buffer: a register slice of a stream that cuts its ready path.

Every unit's ``i.ready`` is its enable, ``~o.valid | o.ready`` (``hdl/pipeline.py``), so
in a chain of units the ready of the last one reaches the enable of every register
of every unit before it through one LUT per unit, in one clock. ``SkidBuffer`` between
two units ends that path: its ``i.ready`` and ``o.valid`` are registers, and
``o.ready`` only reaches the clock enable of its own registers.

Formats: the payload is carried unchanged (any shape). Latency: one clock (a payload
taken at a clock edge is on ``o`` after it). Throughput: one transfer per clock in
and out when ``o`` is ready. Resources: two registers of the payload (the output
register and the skid register, which takes the one transfer that ``i.ready`` could
not yet refuse when ``o`` stalls) and two valid bits.
"""

from amaranth.hdl import Module, Signal
from amaranth.lib import stream, wiring
from amaranth.lib.wiring import In, Out

__all__ = ["SkidBuffer"]


class SkidBuffer(wiring.Component):
    """A register slice of a stream of ``shape``, ready path cut.

    Members
    -------
    i : ``In(stream.Signature(shape))``; ``i.ready`` is a register (high while the skid
        register is empty).
    o : ``Out(stream.Signature(shape))``; ``o.valid`` and ``o.payload`` are registers
        and follow the stream rules (held while ``o.ready`` is low).

    The transfers leave in the order they came, none lost or repeated.
    """

    def __init__(self, shape):
        self.shape = shape
        super().__init__({"i": In(stream.Signature(shape)), "o": Out(stream.Signature(shape))})

    def elaborate(self, platform):
        m = Module()
        skid_valid = Signal(name="skid_valid")
        skid = Signal.like(self.i.payload, name="skid")
        m.d.comb += self.i.ready.eq(~skid_valid)
        with m.If(~self.o.valid | self.o.ready):  # the output register is free
            with m.If(skid_valid):
                m.d.sync += [self.o.payload.eq(skid), self.o.valid.eq(1),
                             skid_valid.eq(0)]
            with m.Else():
                m.d.sync += [self.o.payload.eq(self.i.payload),
                             self.o.valid.eq(self.i.valid)]
        with m.Elif(self.i.valid & ~skid_valid):  # o stalled: the one taken waits
            m.d.sync += [skid.eq(self.i.payload), skid_valid.eq(1)]
        return m
