"""Credit span: a run of stages that never stall, between a credit gate and a FIFO.

A chain of stall-enabled stages (``hdl/pipeline.py``: each register loads on
``~o.valid | o.ready``) carries its last consumer's ready back through every stage's
enable in one clock, so the pipeline put a skid buffer before each stage (2,253 LUT4 and
4,436 FF for seven of them at f7f6ca0). ``CreditSpan`` instead holds the ready of every
stage of the span high, so that their enables are constants and Yosys drops them, and
puts a FIFO at the span's end, in block RAM, which the consumer reads. Nothing is lost:
the gate at the span's start takes a fragment only while fewer than ``credits`` are in
the span or the FIFO (a registered count, as ``StallPipeline(credits=N)`` counts its
own), and the FIFO has ``credits + 1`` words (a FIFO of 2 words takes at most 1
while its output register refills). The span's stages must pass every fragment
they take, one out for one in (a ``FragmentStage`` does); their latency only sets the
throughput: with ``credits`` at least the span's latency plus 3 (the FIFO's two clocks
and the count's one), the span takes a fragment at every clock while the consumer does.

Members
-------
entry : ``In(stream.Signature(entry_shape))``: the producer's stream; ``entry.ready`` is
    the credit register AND ``first.ready``.
first : ``Out(stream.Signature(entry_shape))``: into the span's first stage; ``first.valid``
    is ``entry.valid & credit``, the payload ``entry``'s. Its ready is honoured, so that
    stages that do stall (a test's stall gates) lose nothing either; in the pipeline it
    is 1 (every stage's ``i.ready`` is its enable, ``~o.valid | o.ready``, and the last
    one's ``o.ready`` is ``last.ready``), which Yosys propagates in a flat netlist.
last : ``In(stream.Signature(exit_shape))``: out of the span's last stage; ``last.ready``
    is 1.
exit : ``Out(stream.Signature(exit_shape))``: to the consumer, from the FIFO's output
    register (``hdl.block_fifo.BlockFIFO``, Amaranth's ``SyncFIFOBuffered`` clock for clock:
    a fragment written is on ``exit``
    two clocks later).

Formats: the payloads are carried unchanged. Latency: the span's, plus 2 clocks.
Throughput: one fragment per clock (see above). Resources: the FIFO (``credits`` words
of ``exit_shape`` in block RAM, ceil(bits / 36) DP16KD for up to 512 words, and its
output register), a count to ``credits`` and its compare.

Attributes (for the checks): ``count``, the fragments taken and not yet read out of
``exit``; ``credit``; ``overflow``, high if the span's last stage offers a fragment that
the FIFO cannot take (never, by the count: ``tests/test_credit_span.py``, formal
``credit_span.credits``); ``fifo``.
"""

from amaranth.hdl import Module, Mux, Signal, Value
from amaranth.lib import stream, wiring
from amaranth.lib.wiring import In, Out

from hdl.block_fifo import BlockFIFO

__all__ = ["CreditSpan", "CreditedFIFO", "credits_for"]


def credits_for(latency: int) -> int:
    """The credits that keep a span of ``latency`` clocks at one fragment per clock (its
    latency, the FIFO's 2 clocks and the count's 1), rounded up to a power of two (the
    words of the FIFO's memory)."""
    if not isinstance(latency, int) or isinstance(latency, bool) or latency < 0:
        raise ValueError(f"latency must be a non-negative int, not {latency!r}")
    return 1 << (latency + 2).bit_length()


class CreditedFIFO:
    """The credit rule that ``CreditSpan`` and ``StallPipeline(credits=N)`` share: a
    ``BlockFIFO`` of ``credits + 1`` words of ``width`` bits, ``count`` (the items taken
    and not yet read out of it) and ``credit``, the register ``count < credits`` after
    the clock's take and pop, which the owner makes its ``i.ready``. ``overflow``: a
    write the FIFO refused (never, by the count). The owner adds ``fifo`` as a
    submodule and calls :meth:`connect`."""

    def __init__(self, width: int, credits: int):
        self.credits = credits
        self.fifo = BlockFIFO(width=width, depth=credits + 1)
        self.count = Signal(range(credits + 1), name="count")
        self.credit = Signal(init=1, name="credit")
        self.overflow = Signal(name="overflow")

    def connect(self, m, *, take, w_valid, w_data, o):
        """Write ``w_data`` while ``w_valid``, read out into the stream ``o``; count
        ``take`` (an item that will be written) in and ``o``'s transfers out."""
        q = self.fifo
        pop = o.valid & o.ready
        m.d.comb += [
            q.w_data.eq(w_data),
            q.w_en.eq(w_valid),
            self.overflow.eq(w_valid & ~q.w_rdy),
            o.valid.eq(q.r_rdy),
            o.payload.eq(q.r_data),
            q.r_en.eq(o.ready),
        ]
        # The next count is count + take - pop. Its three values and their compares
        # come from the count register alone, and take and pop only choose among them:
        # take (the producer's valid through the credit) into one adder and a compare
        # behind it was the lighting stage's limit once (7.64 ns at 0ed9e35, seed 3).
        count = self.count
        up, down = Signal.like(count, name="count_up"), Signal.like(count, name="count_down")
        m.d.comb += [up.eq(count + 1), down.eq(count - 1)]
        more, fewer = Signal(name="count_more"), Signal(name="count_fewer")
        m.d.comb += [more.eq(take & ~pop), fewer.eq(pop & ~take)]
        m.d.sync += [
            count.eq(Mux(more, up, Mux(fewer, down, count))),
            self.credit.eq(Mux(more, up < self.credits,
                               Mux(fewer, down < self.credits, count < self.credits))),
        ]


class CreditSpan(wiring.Component):
    """The gate and the FIFO around a span of stages that never stall (see the module
    text); ``credits`` a positive int."""

    def __init__(self, entry_shape, exit_shape, credits: int):
        if not isinstance(credits, int) or isinstance(credits, bool) or credits < 1:
            self._MustUse__silence = True  # never built: no "created but never used"
            raise ValueError(f"credits must be a positive int, not {credits!r}")
        self.credits = credits
        super().__init__({
            "entry": In(stream.Signature(entry_shape)),
            "first": Out(stream.Signature(entry_shape)),
            "last": In(stream.Signature(exit_shape)),
            "exit": Out(stream.Signature(exit_shape)),
        })
        self._rule = rule = CreditedFIFO(len(Value.cast(self.last.payload)), credits)
        self.count, self.credit, self.overflow = rule.count, rule.credit, rule.overflow

    @property
    def fifo(self):
        return self._rule.fifo

    def elaborate(self, platform):
        m = Module()
        m.submodules.fifo = self.fifo
        m.d.comb += [
            self.entry.ready.eq(self.credit & self.first.ready),
            self.first.valid.eq(self.entry.valid & self.credit),
            self.first.payload.eq(self.entry.payload),
            self.last.ready.eq(1),
        ]
        self._rule.connect(m, take=self.entry.valid & self.credit & self.first.ready,
                           w_valid=self.last.valid, w_data=self.last.payload, o=self.exit)
        return m
