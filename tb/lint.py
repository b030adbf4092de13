"""The Verilator warnings the project accepts on Amaranth's Verilog, and nothing else.

Amaranth's Verilog relies on Verilog's own width rules, so these show on every unit
and say nothing about the design:

* WIDTHEXPAND, WIDTHTRUNC: operands are extended or truncated where Amaranth's
  semantics already fixed the result width (``a + 5'h10`` into a 25-bit sum,
  ``! payload`` for ``payload == 0``).
* PROCASSINIT: registers get their reset value as an initialiser and again under
  ``rst``.
* UNUSEDSIGNAL: intermediate wires of which only some bits are used.

Every other ``-Wall`` warning fails the lint test and the Verilator build.
"""

ACCEPTED_WARNINGS = ("WIDTHEXPAND", "WIDTHTRUNC", "PROCASSINIT", "UNUSEDSIGNAL")


def waiver_args() -> list[str]:
    return [f"-Wno-{w}" for w in ACCEPTED_WARNINGS]
