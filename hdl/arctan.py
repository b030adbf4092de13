"""Arctan ROM: the equi-angular address correction a' = (4/pi) atan(a) of a cube face."""

from amaranth.hdl import Module, Mux, Signal, signed, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from hdl.pipeline import StallPipeline
from model.arctan import ArctanParams

__all__ = ["ARCTAN_LATENCY", "ArctanRom", "arctan_latency", "arctan_stages"]

#: Clocks from ``a`` to ``(y, clamped)`` in :func:`arctan_stages`.
ARCTAN_LATENCY = 5


def arctan_latency(address_register: bool = False) -> int:
    """Clocks of :func:`arctan_stages` (and :class:`ArctanRom`): ``ARCTAN_LATENCY``, one
    more with ``address_register``."""
    return ARCTAN_LATENCY + bool(address_register)


class ArctanRom(wiring.Component):
    """Cube-face address correction, ``y ~= (4/pi) atan(a)`` on [-1, 1].

    The formats, the algorithm, the widths and the measured error are documented in
    ``model/arctan.py``, which also computes the table this unit holds in ROM.

    Parameters
    ----------
    frac, segment_bits, guard_bits : int
        See :class:`model.arctan.ArctanParams` (defaults 14, 7, 4): F fraction bits of
        input and output, 2**K interpolation segments over [0, 1], table guard bits.
    address_register : bool
        The table's address from registers, a clock more (default False; see
        :func:`arctan_stages`; the cube sampler's choice).

    Members
    -------
    i : ``In(stream.Signature(StructLayout({"a": signed(F+2)})))``
        ``a`` in S1.F (``FACE_COORD`` at the default F = 14), any code.
    o : ``Out(stream.Signature(StructLayout({"y": signed(F+2), "clamped": unsigned(1)})))``
        ``y`` in S1.F, in [-1.0, 1.0] (both ends exact), ``y(-a) == -y(a)``; error at
        most 0.615 ulp of 2**-14 at the defaults. Out-of-range input (|a| > 1.0) is
        saturation: ``y`` is +-1.0 with the sign of ``a`` and ``clamped`` is 1.

    Latency 5 clocks (1: sign, magnitude and clamp, and the ROM's address register;
    2: ROM read; 3, 4: multiply, with its operand and product registers; 5: add, round
    and sign, in one carry chain; one carry chain, multiply or read per stage, for a
    200 MHz ECP5 target); 6 with ``address_register`` (1: sign, magnitude and the clamp
    flag; 1a: the clamp, the ROM's address register); throughput one result per clock
    when ``o`` is not stalled.
    Resources at the defaults: one 12x7 unsigned multiplier (d x t), one 129 x 31-bit ROM
    (3,999 bits: c0 19 bits, d 12 bits), a 16-bit negator, two 26-bit adders side by side.
    """

    #: the default build's (``address_register=False``); an instance has its own
    latency = ARCTAN_LATENCY

    def __init__(self, *, frac=14, segment_bits=7, guard_bits=4, address_register=False):
        self.params = ArctanParams(frac=frac, segment_bits=segment_bits,
                                   guard_bits=guard_bits)
        self.address_register = bool(address_register)
        self.latency = arctan_latency(self.address_register)
        p = self.params
        self.input_layout = data.StructLayout({"a": signed(p.width)})
        self.output_layout = data.StructLayout({
            "y": signed(p.width),
            "clamped": unsigned(1),
        })
        super().__init__({
            "i": In(stream.Signature(self.input_layout)),
            "o": Out(stream.Signature(self.output_layout)),
        })

    def elaborate(self, platform):
        m = Module()
        pipe = StallPipeline(m, self.i, self.o, self.latency, platform=platform)
        y, clamped = arctan_stages(m, pipe, self.i.payload.a, self.params,
                                   address_register=self.address_register)
        m.d.comb += [self.o.payload.y.eq(y), self.o.payload.clamped.eq(clamped)]
        return m


def arctan_stages(m, pipe: StallPipeline, a, p: ArctanParams, *, prefix="atan",
                  address_register=False):
    """The ROM's datapath inside another unit's pipeline.

    Takes ``a`` (signed, F + 2 bits) at stage 0 and returns the registered ``(y, clamped)``
    of stage :func:`arctan_latency` (``ARCTAN_LATENCY``, one more with
    ``address_register``); the caller delays its side data by the same count with
    ``pipe.delay``.

    ``address_register``: stage 1 registers |a| and the clamp flag, and the table's
    address is one LUT from those registers (the clamp), instead of stage 1's sign,
    negation, clamp test and clamp, five LUTs, then the route to the block RAM's address
    port (the cube sampler's limit in the pipeline, 5.40 ns at 943f4b3, and into u1,
    5.11 ns at 139dbcd); a clock more of latency, the same bits.

    The table is ``pipe.rom(..., name=prefix + "_table")`` and the product
    ``pipe.mul(..., name=prefix + "_prod4")``: ECP5 primitives when ``pipe`` was built
    with an ECP5 platform (``hdl/ecp5.py``), otherwise their behavioural twins.
    """
    F, T, W = p.frac, p.t_bits, p.width
    if len(a) != W:
        raise ValueError(f"a is {len(a)} bits, the arctan ROM was built for {W}")

    def reg(value, name, shape=None):
        return pipe.reg(value, name=f"{prefix}_{name}", shape=shape)

    # 1: sign-magnitude; |a| of the most negative code is 2**(F+1), which still fits W
    # unsigned bits, so the W-bit magnitude never wraps. Beyond 1.0 it is clamped to 1.0.
    # |a| > 1.0 is read from the bits of a (no carry chain beside the negation): a >= 0
    # is over when a[F] and some lower bit are set, a < 0 (a = -2**(F+1) + a[:F+1]) when
    # a[F] is clear.
    neg0 = a[-1]
    mag0 = Signal(unsigned(W), name=f"{prefix}_mag0")
    m.d.comb += mag0.eq(Mux(neg0, -a, a))
    over0 = Signal(name=f"{prefix}_over0")
    m.d.comb += over0.eq(Mux(neg0, ~a[F], a[F] & (a[:F] != 0)))
    u0 = Signal(unsigned(F + 1), name=f"{prefix}_u0")  # in [0, 2**F]
    if address_register:
        # 1: the magnitude and the clamp flag registered apart (the flag's OR of F bits
        # and the negation side by side); 1a: u = min(|a|, 1.0), one LUT from them, is
        # the table's address and the register u1
        mag1, over1 = reg(mag0, "mag1"), reg(over0, "over1")
        m.d.comb += u0.eq(Mux(over1, p.one, mag1))
        neg1, clamped1 = reg(reg(neg0, "neg1"), "neg1a"), reg(over1, "clamped1")
    else:
        m.d.comb += u0.eq(Mux(over0, p.one, mag0))
        neg1, clamped1 = reg(neg0, "neg1"), reg(over0, "clamped1")
    u1 = reg(u0, "u1")
    # 2: ROM row idx = u >> T in [0, 2**K] (u = 1.0 reads row 2**K): its address
    # register is stage 1 (as u1), its data register stage 2 (pipe.rom: on ECP5 the
    # block RAM's own output register); a clock later with address_register
    c0, d = p.table
    tab2 = pipe.rom([int(x) | int(y) << p.c0_bits for x, y in zip(c0, d, strict=True)],
                    u0[T:], name=f"{prefix}_table",
                    shape=data.StructLayout({"c0": unsigned(p.c0_bits),
                                             "d": unsigned(p.d_bits)}))
    neg2, clamped2 = reg(neg1, "neg2"), reg(clamped1, "clamped2")
    # 3, 4: d * t, (G-K+1) x T bits unsigned -> G-K+1+T bits: the operand registers at
    # 3, the product at 4 (pipe.mul: on ECP5 the DSP's own); at T = 0 (K = F) there is
    # no position inside a segment and no multiplier.
    # Beside it, c0 * 2**T plus half an output ulp (for the rounding of stage 5), and
    # that minus one output ulp (for the negation).
    R = p.round_bits
    if T:
        t2 = reg(u1[:T], "t2")
        prod4 = pipe.mul(tab2.d, t2, name=f"{prefix}_prod4")
    else:
        prod4 = 0
    half = (1 << (R - 1)) if R else 0
    c0h3 = reg((tab2.c0 << T) + half, "c0h3", unsigned(p.table_frac + T + 1))
    c0h4 = reg(c0h3, "c0h4")
    c0m4 = reg(c0h3 - (1 << R), "c0m4", signed(p.table_frac + T + 2))
    neg4 = pipe.delay(neg2, 2, name=f"{prefix}_neg")
    clamped4 = pipe.delay(clamped2, 2, name=f"{prefix}_clamped")
    # 5: f = c0 * 2**T + d * t at G+T fraction bits, exact; it is at most 1.0 = 2**(G+T)
    # (the interpolation stays between two samples), G+T+1 bits. Round half up (the
    # magnitude is >= 0, so that is ties away from zero) by R = G+T-F bits to F+1 bits,
    # r = (f + half) >> R, then apply the sign: -y(a) == y(-a) exactly. The negation is
    # -r = ~(r - 1) = ~((f + half - 2**R) >> R), a carry chain beside that of r: the
    # sign picks.
    r = Signal(unsigned(F + 1), name=f"{prefix}_r")  # in [0, 2**F]
    m.d.comb += r.eq((c0h4 + prod4) >> R)
    nr = Signal(signed(W), name=f"{prefix}_nr")  # -r, in [-2**F, 0]
    m.d.comb += nr.eq(~((c0m4 + prod4) >> R))
    return reg(Mux(neg4, nr, r), "y5", signed(W)), reg(clamped4, "clamped5")
