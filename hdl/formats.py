"""``model/formats.py``'s rounding and saturation as logic, built for few carry cells.

Both give the model's bits (``round_shift``, ``saturate``); what they change is the
netlist Yosys makes of them:

- ``round_shift(v, k)`` written as ``(v + 2**(k-1) - v[-1]) >> k`` is one carry chain
  over all of v's bits, since the addend's low bits depend on the sign. Here the chain
  spans only the kept bits and the half bit: ``((v >> (k-1)) + c) >> 1``, whose carry-in
  ``c`` is 1 unless v is negative with all k - 1 bits below the half bit zero (the
  ties of a negative v, which go down), an OR of those bits in LUTs.
- ``saturate(v, fmt)`` written as ``v > max`` and ``v < min`` is two carry chains over
  v. Every format's range is a power of two (``Fixed``), so overflow is "the bits above
  the format's are not all copies of its sign" (signed) or "some bit above, or the sign,
  is set" (unsigned): LUTs only.

In the perspective unit (17 planes, each rounded twice and saturated twice) these forms
took Yosys ``synth_ecp5`` from 7,101 LUT4 + 2,823 CCU2C to 7,456 LUT4 + 1,419 CCU2C, the
same bits (the unit alone, its ports registered; an ad hoc run).
"""

from amaranth.hdl import Const, Mux, Signal, Value, signed, unsigned

from model.formats import Fixed

__all__ = ["round_shift", "round_shift_parts", "saturate", "shape_of"]


def shape_of(fmt: Fixed):
    """The Amaranth shape of a format's codes."""
    return signed(fmt.width) if fmt.signed else unsigned(fmt.width)


def round_shift(v, k: int) -> Value:
    """``v / 2**k`` rounded to nearest, ties away from zero (``model.formats.round_shift``),
    for a constant ``k >= 0``. The result is signed if v is."""
    v = Value.cast(v)
    if not isinstance(k, int) or k < 0:
        raise ValueError(f"round_shift needs a constant shift k >= 0, not {k!r}")
    if k == 0:
        return v
    kept, carry = round_shift_parts(v, k)
    return (kept + carry).shift_right(1)


def round_shift_parts(v, k: int) -> tuple[Value, Value]:
    """``(kept, carry)`` with ``round_shift(v, k) == (kept + carry) >> 1``, for a constant
    ``k >= 1``: the two halves of the rounding, for a pipeline that registers between
    them (the carry's OR and the sum's carry chain in different clocks)."""
    v = Value.cast(v)
    if not isinstance(k, int) or k < 1:
        raise ValueError(f"round_shift_parts needs a constant shift k >= 1, not {k!r}")
    # the kept bits and the half bit (arithmetic for a signed v)
    kept = v.shift_right(k - 1)
    if not v.shape().signed:
        return kept, Const(1, 1)
    below = v[:k - 1].any() if k > 1 else Const(0, 1)
    # v + 2**(k-1) - s = (kept + 1) 2**(k-1) + (low - s): the low part borrows only
    # when s = 1 and low = 0
    return kept, ~v[-1] | below


def saturate(m, v, fmt: Fixed, name: str):
    """(v clamped to ``fmt``'s codes, overflow flag) as two combinational signals, like
    ``model.formats.saturate``; v is any integer value (its shape says its sign)."""
    v = Value.cast(v)
    n, vs = len(v), v.shape().signed
    w, fs = fmt.width, fmt.signed
    out = Signal(shape_of(fmt), name=name)
    over = Signal(name=f"{name}_over")
    if fs:
        if vs and n > w:  # in range iff bits [w-1, n) are all equal
            top = v[w - 1:]
            m.d.comb += over.eq(~(top.all() | ~top.any()))
            m.d.comb += out.eq(Mux(over, Mux(v[-1], fmt.min_code, fmt.max_code), v[:w]))
        elif not vs and n > w - 1:  # in range iff bits [w-1, n) are zero
            m.d.comb += over.eq(v[w - 1:].any())
            m.d.comb += out.eq(Mux(over, fmt.max_code, v[:w]))
        else:
            m.d.comb += [over.eq(0), out.eq(v)]
    else:
        neg = v[-1] if vs else Const(0, 1)
        body = v[:n - 1] if vs else v  # the magnitude bits when v >= 0
        big = body[w:].any() if len(body) > w else Const(0, 1)
        m.d.comb += [
            over.eq(neg | big),
            out.eq(Mux(neg, 0, Mux(big, fmt.max_code, body[:w] if len(body) >= w
                                   else body))),
        ]
    return out, over
