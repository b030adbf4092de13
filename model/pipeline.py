"""Cycle model of the stall rule every VISA+ unit shares (see ``hdl/pipeline.py``).

A unit of latency L is L register stages that all advance together when
``en = ~o.valid | o.ready``; ``i.ready = en``. So a result leaves exactly L enabled
clocks after its input was accepted, order is kept, and bubbles only vanish when the
output stage is empty. The model predicts, for every clock, the unit's ``o.valid``,
which input the ``o.payload`` belongs to, and ``i.ready``, from the history of
``i.valid`` and ``o.ready`` alone.
"""

from __future__ import annotations

__all__ = ["StallPipelineModel"]


class StallPipelineModel:
    """Predicts the stream outputs of a global-stall pipeline of ``latency`` stages.

    Slots hold a token (any object, typically the index of the input vector) or None.
    """

    def __init__(self, latency: int):
        if not isinstance(latency, int) or latency < 1:
            raise ValueError(f"latency must be a positive int, not {latency!r}")
        self.latency = latency
        self.slots: list = [None] * latency

    def outputs(self, out_ready: bool) -> tuple[bool, object, bool]:
        """(o.valid, token at the output, i.ready) during the current clock."""
        token = self.slots[-1]
        out_valid = token is not None
        in_ready = (not out_valid) or bool(out_ready)
        return out_valid, token, in_ready

    def clock(self, in_valid: bool, in_token, out_ready: bool) -> bool:
        """Advance one clock edge; returns whether the input was accepted."""
        _, _, en = self.outputs(out_ready)
        if en:
            self.slots = [in_token if in_valid else None, *self.slots[:-1]]
        return en and bool(in_valid)
