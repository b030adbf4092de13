"""The stall rule every VISA+ unit shares, and the helpers that build it.

Every unit is a fully pipelined datapath of ``latency`` register stages with one
global enable, ``en = ~o.valid | o.ready``, which is also ``i.ready``: one result per
clock when the output is not stalled, and when it is, every stage holds. The whole
rule is modelled cycle by cycle in ``model/pipeline.py``.

``i.ready`` depends combinationally on ``o.ready`` (no skid buffer); a chain of units
therefore has one ready path through all of them. That is cheap and exact at unit
level; the pixel pipeline decides where to cut the path with skid buffers.
"""

from amaranth.hdl import Cat, Signal, Value, ValueCastable

from model.formats import DSP_OPERAND_BITS

__all__ = ["StallPipeline", "dsp_mul"]


class StallPipeline:
    """Valid bits and the global enable of a stall pipeline.

    Parameters
    ----------
    m : Module
    i, o : stream interfaces of the component (``i`` flipped)
    latency : int
        Register stages from ``i`` to ``o``.
    """

    def __init__(self, m, i, o, latency: int):
        if latency < 1:
            raise ValueError(f"latency must be at least 1, not {latency}")
        self.m = m
        self.en = Signal()
        self.valid = Signal(latency)
        m.d.comb += [
            self.en.eq(~o.valid | o.ready),
            i.ready.eq(self.en),
            o.valid.eq(self.valid[-1]),
        ]
        with m.If(self.en):
            m.d.sync += self.valid.eq(Cat(i.valid, self.valid[:-1]))

    def reg(self, value, *, name: str, shape=None) -> Signal:
        """A register of ``value`` that loads when the pipeline advances.

        A struct view keeps its layout (the register is a view of the same layout).
        """
        if shape is None:
            shape = value.shape() if isinstance(value, ValueCastable) else Value.cast(value).shape()
        sig = Signal(shape, name=name)
        with self.m.If(self.en):
            self.m.d.sync += sig.eq(value)
        return sig

    def delay(self, value, cycles: int, *, name: str) -> Value:
        """``value`` delayed by ``cycles`` enabled clocks (0 gives ``value`` itself)."""
        for k in range(cycles):
            value = self.reg(value, name=f"{name}_d{k + 1}")
        return value


def dsp_mul(a, b):
    """``a * b``, refusing at elaboration any operand wider than one MULT18X18D takes."""
    a, b = Value.cast(a), Value.cast(b)
    for operand in (a, b):
        if len(operand) > DSP_OPERAND_BITS:
            raise ValueError(
                f"multiplier operand of {len(operand)} bits exceeds the "
                f"{DSP_OPERAND_BITS}-bit DSP limit; split it or narrow the format")
    return a * b
