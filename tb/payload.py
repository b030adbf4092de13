"""Packing of stream payloads by their ``data.StructLayout``.

Amaranth exports a struct payload as one vector, first field at the least
significant bit. Both the Amaranth-simulator harness and the cocotb benches move
payloads as one integer and convert with these two functions, so the field order
and sign rules live in exactly one place.
"""

from __future__ import annotations

import numpy as np
from amaranth.hdl import Shape
from amaranth.lib import data

__all__ = ["fields_of", "pack", "take", "unpack"]


def fields_of(layout: data.StructLayout, prefix: str = "", base: int = 0
              ) -> list[tuple[str, int, int, bool]]:
    """(name, offset, width, signed) of every leaf field, in offset order.

    Fields of nested struct layouts are named by their path, ``"outer.inner"``.
    """
    if not isinstance(layout, data.StructLayout):
        raise TypeError(f"expected a StructLayout, not {layout!r}")
    out = []
    for name, field in layout:
        if isinstance(field.shape, data.StructLayout):
            out += fields_of(field.shape, f"{prefix}{name}.", base + field.offset)
        else:
            out.append((prefix + name, base + field.offset, field.width,
                        Shape.cast(field.shape).signed))
    return sorted(out, key=lambda f: f[1])


def pack(layout: data.StructLayout, values: dict, index: int) -> int:
    """One payload integer from element ``index`` of each field array in ``values``."""
    word = 0
    for name, offset, width, signed in fields_of(layout):
        v = int(values[name][index])
        lo, hi = (-(1 << (width - 1)), (1 << (width - 1)) - 1) if signed else (0, (1 << width) - 1)
        if not lo <= v <= hi:
            raise ValueError(f"field {name!r} value {v} does not fit {width} bits "
                             f"({'signed' if signed else 'unsigned'})")
        word |= (v & ((1 << width) - 1)) << offset
    return word


def unpack(layout: data.StructLayout, word: int) -> dict[str, int]:
    """Field values (signed fields sign-extended) of one payload integer."""
    out = {}
    for name, offset, width, signed in fields_of(layout):
        v = (word >> offset) & ((1 << width) - 1)
        if signed and v >> (width - 1):
            v -= 1 << width
        out[name] = v
    return out


def take(values: dict, index: int) -> dict[str, int]:
    """Element ``index`` of every field array, as Python ints."""
    return {k: int(np.asarray(v)[index]) for k, v in values.items()}
