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

__all__ = ["fields_of", "pack", "pack_all", "take", "unpack"]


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


def pack_all(layout: data.StructLayout, values: dict) -> list[int]:
    """``[pack(layout, values, k) for k in range(n)]``, field by field over whole arrays
    (a frame's thousands of setup records: ``pack`` per record took seconds)."""
    fields = fields_of(layout)
    if not fields:
        return []
    n = len(values[fields[0][0]])
    words = [0] * n
    for name, offset, width, signed in fields:
        lo, hi = (-(1 << (width - 1)), (1 << (width - 1)) - 1) if signed else (0, (1 << width) - 1)
        if width < 63:
            v = np.asarray(values[name], dtype=np.int64)
            bad = np.flatnonzero((v < lo) | (v > hi))
            items = (v & ((1 << width) - 1)).tolist()
        else:  # wider than int64: Python ints
            v = [int(x) for x in values[name]]
            bad = [k for k, x in enumerate(v) if not lo <= x <= hi]
            items = [x & ((1 << width) - 1) for x in v]
        if len(v) != n:
            raise ValueError(f"field {name!r} has {len(v)} values, {fields[0][0]!r} has {n}")
        if len(bad):
            k = int(bad[0])
            raise ValueError(f"field {name!r} value {int(v[k])} (element {k}) does not fit "
                             f"{width} bits ({'signed' if signed else 'unsigned'})")
        for k, x in enumerate(items):
            if x:
                words[k] |= x << offset
    return words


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
