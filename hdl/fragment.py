"""A unit placed in the fragment stream: it reads some fields and passes the rest on.

The pixel pipeline moves one wide fragment (a ``data.StructLayout`` of named fields)
from stage to stage. Each datapath unit only knows its own input and output fields;
``FragmentStage`` picks the unit's inputs out of the fragment by name, carries every
other field around the unit (``hdl/sideband.py``: a delay line advanced with the
unit's own enable, so it costs no handshake), and merges the unit's outputs back in.
``model/fragment.py`` does the same to the models' dictionaries, so the frame model
is the chain of the unit models.
"""

from amaranth.hdl import Module
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from hdl.block_fifo import BlockFIFO
from hdl.sideband import Sideband

__all__ = ["FragmentStage", "layout_fields"]


def layout_fields(layout: data.StructLayout) -> dict:
    return {name: field.shape for name, field in layout}


class FragmentStage(wiring.Component):
    """``unit`` inside a fragment stream.

    Parameters
    ----------
    unit : wiring.Component
        Follows the shared stall rule (``hdl/pipeline.py``); its ``input_layout`` fields
        are taken from the fragment by name (or through ``inputs``).
    fragment : dict of name -> shape
        The fields of the incoming fragment.
    inputs : dict, optional
        unit input field -> fragment field, where the names differ.
    outputs : dict, optional
        unit output field -> fragment field, where the names differ.
    drop : iterable of str
        Fragment fields not needed after this stage.
    fifo_depth : int, optional
        For a unit that does not follow the fixed-latency stall rule (the lighting
        stage takes several clocks for a pixel with many lights): the side fields wait
        in a first-word-fall-through FIFO of this depth (in block RAM, read ahead: the
        unit's latency must be 2 or more) instead of a delay line, pushed
        when the unit accepts a fragment and popped when its result leaves. The depth
        must be at least the number of fragments the unit can hold; a full FIFO holds
        the input back, so it can only cost throughput, never data.

    Members
    -------
    i : ``In(stream.Signature(StructLayout(fragment)))``
    o : ``Out(stream.Signature(StructLayout(out_fields)))``: the fragment without the
        dropped fields, the unit's outputs replacing fields of the same name.
    unit : the wrapped unit (its other ports, memories and state, are the caller's).
    """

    def __init__(self, unit, fragment: dict, *, inputs=None, outputs=None, drop=(),
                 fifo_depth=None):
        self.unit = unit
        self.latency = unit.latency
        self.fifo_depth = fifo_depth
        if fifo_depth and unit.latency < 2:
            raise ValueError(f"a FIFO-mode stage needs a unit of latency 2 or more (its side "
                             f"data reaches the FIFO's output 2 clocks after the write), "
                             f"not {unit.latency}")
        inputs = dict(inputs or {})
        outputs = dict(outputs or {})
        self.input_map = {f: inputs.get(f, f) for f in layout_fields(unit.input_layout)}
        self.output_map = {f: outputs.get(f, f) for f in layout_fields(unit.output_layout)}
        missing = [src for src in self.input_map.values() if src not in fragment]
        if missing:
            raise ValueError(f"{type(unit).__name__} needs fragment fields {missing} that the "
                             f"fragment does not have")
        unknown = [f for f in drop if f not in fragment]
        if unknown:
            raise ValueError(f"cannot drop {unknown}: not in the fragment")
        produced = set(self.output_map.values())
        self.side_fields = {k: v for k, v in fragment.items()
                            if k not in produced and k not in set(drop)}
        out_shapes = layout_fields(unit.output_layout)
        self.out_fields = dict(self.side_fields)
        for f, dst in self.output_map.items():
            self.out_fields[dst] = out_shapes[f]
        self.side_layout = data.StructLayout(self.side_fields)
        # with nothing to carry, the unit alone (no zero-width side registers)
        self.sideband = (None if fifo_depth or not self.side_fields
                         else Sideband(unit, self.side_layout))
        super().__init__({
            "i": In(stream.Signature(data.StructLayout(fragment))),
            "o": Out(stream.Signature(data.StructLayout(self.out_fields))),
        })

    def elaborate(self, platform):
        m = Module()
        frag, out = self.i.payload, self.o.payload
        if self.fifo_depth:
            m.submodules.unit = unit = self.unit
            # in block RAM (read ahead into a register: a word is at the output two
            # clocks after its write, long before the unit's result), not LUT RAM and
            # its read multiplexers (the lighting stage's: 136 TRELLIS_DPR16X4)
            m.submodules.side_fifo = side = BlockFIFO(
                width=self.side_layout.size, depth=self.fifo_depth)
            unit_in, unit_out = unit.i.payload, unit.o.payload
            side_in = data.View(self.side_layout, side.w_data)
            side_out = data.View(self.side_layout, side.r_data)
            m.d.comb += [
                unit.i.valid.eq(self.i.valid & side.w_rdy),
                self.i.ready.eq(unit.i.ready & side.w_rdy),
                side.w_en.eq(self.i.valid & self.i.ready),
                self.o.valid.eq(unit.o.valid),
                unit.o.ready.eq(self.o.ready),
                side.r_en.eq(self.o.valid & self.o.ready),
            ]
        elif self.sideband is None:
            m.submodules.unit = unit = self.unit
            unit_in, unit_out = unit.i.payload, unit.o.payload
            side_in = side_out = None
            m.d.comb += [
                unit.i.valid.eq(self.i.valid),
                self.i.ready.eq(unit.i.ready),
                self.o.valid.eq(unit.o.valid),
                unit.o.ready.eq(self.o.ready),
            ]
        else:
            m.submodules.sideband = sb = self.sideband
            unit_in, unit_out = sb.i.payload.unit, sb.o.payload.unit
            side_in, side_out = sb.i.payload.side, sb.o.payload.side
            m.d.comb += [
                sb.i.valid.eq(self.i.valid),
                self.i.ready.eq(sb.i.ready),
                self.o.valid.eq(sb.o.valid),
                sb.o.ready.eq(self.o.ready),
            ]
        for f, src in self.input_map.items():
            m.d.comb += getattr(unit_in, f).eq(getattr(frag, src))
        for k in self.side_fields:
            m.d.comb += getattr(side_in, k).eq(getattr(frag, k))
            m.d.comb += getattr(out, k).eq(getattr(side_out, k))
        for f, dst in self.output_map.items():
            m.d.comb += getattr(out, dst).eq(getattr(unit_out, f))
        return m
