"""Arctan ROM: the equi-angular address correction a' = (4/pi) atan(a) of a cube face."""

from amaranth.hdl import Module, Mux, Signal, signed, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from hdl.pipeline import StallPipeline, dsp_mul
from model.arctan import ArctanParams

__all__ = ["ARCTAN_LATENCY", "ArctanRom", "arctan_stages"]

#: Clocks from ``a`` to ``(y, clamped)`` in :func:`arctan_stages`.
ARCTAN_LATENCY = 4


class ArctanRom(wiring.Component):
    """Cube-face address correction, ``y ~= (4/pi) atan(a)`` on [-1, 1].

    The formats, the algorithm, the widths and the measured error are documented in
    ``model/arctan.py``, which also computes the table this unit holds in ROM.

    Parameters
    ----------
    frac, segment_bits, guard_bits : int
        See :class:`model.arctan.ArctanParams` (defaults 14, 7, 4): F fraction bits of
        input and output, 2**K interpolation segments over [0, 1], table guard bits.

    Members
    -------
    i : ``In(stream.Signature(StructLayout({"a": signed(F+2)})))``
        ``a`` in S1.F (``FACE_COORD`` at the default F = 14), any code.
    o : ``Out(stream.Signature(StructLayout({"y": signed(F+2), "clamped": unsigned(1)})))``
        ``y`` in S1.F, in [-1.0, 1.0] (both ends exact), ``y(-a) == -y(a)``; error at
        most 0.615 ulp of 2**-14 at the defaults. Out-of-range input (|a| > 1.0) is
        saturation: ``y`` is +-1.0 with the sign of ``a`` and ``clamped`` is 1.

    Latency 4 clocks (1: sign, magnitude and clamp; 2: ROM read; 3: multiply; 4: add,
    round and sign); throughput one result per clock when ``o`` is not stalled.
    Resources at the defaults: one 12x7 unsigned multiplier (d x t), one 129 x 31-bit ROM
    (3,999 bits: c0 19 bits, d 12 bits), a 16-bit negator at each end, a 26-bit adder.
    """

    latency = ARCTAN_LATENCY

    def __init__(self, *, frac=14, segment_bits=7, guard_bits=4):
        self.params = ArctanParams(frac=frac, segment_bits=segment_bits,
                                   guard_bits=guard_bits)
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
        pipe = StallPipeline(m, self.i, self.o, self.latency)
        y, clamped = arctan_stages(m, pipe, self.i.payload.a, self.params)
        m.d.comb += [self.o.payload.y.eq(y), self.o.payload.clamped.eq(clamped)]
        return m


def arctan_stages(m, pipe: StallPipeline, a, p: ArctanParams, *, prefix="atan"):
    """The ROM's datapath inside another unit's pipeline.

    Takes ``a`` (signed, F + 2 bits) at stage 0 and returns the registered ``(y, clamped)``
    of stage ``ARCTAN_LATENCY``; the caller delays its side data by the same count with
    ``pipe.delay``. The table is added as ``m.submodules[prefix + "_table"]``.
    """
    F, T, W = p.frac, p.t_bits, p.width
    if len(a) != W:
        raise ValueError(f"a is {len(a)} bits, the arctan ROM was built for {W}")

    def reg(value, name, shape=None):
        return pipe.reg(value, name=f"{prefix}_{name}", shape=shape)

    # 1: sign-magnitude; |a| of the most negative code is 2**(F+1), which still fits W
    # unsigned bits, so the W-bit magnitude never wraps. Beyond 1.0 it is clamped to 1.0.
    neg0 = a[-1]
    mag0 = Signal(unsigned(W), name=f"{prefix}_mag0")
    m.d.comb += mag0.eq(Mux(neg0, -a, a))
    over0 = mag0 > p.one
    u1 = reg(Mux(over0, p.one, mag0), "u1", unsigned(F + 1))  # in [0, 2**F]
    neg1, clamped1 = reg(neg0, "neg1"), reg(over0, "clamped1")
    # 2: ROM row idx = u >> T in [0, 2**K] (u = 1.0 reads row 2**K); the read port's own
    # register is this stage
    c0, d = p.table
    table = Memory(
        shape=data.StructLayout({"c0": unsigned(p.c0_bits), "d": unsigned(p.d_bits)}),
        depth=p.rows,
        init=[{"c0": int(x), "d": int(y)} for x, y in zip(c0, d, strict=True)])
    m.submodules[f"{prefix}_table"] = table
    rd = table.read_port(domain="sync")
    m.d.comb += [rd.addr.eq(u1[T:]), rd.en.eq(pipe.en)]
    neg2, clamped2 = reg(neg1, "neg2"), reg(clamped1, "clamped2")
    # 3: d * t, (G-K+1) x T bits unsigned -> G-K+1+T bits; at T = 0 (K = F) there is no
    # position inside a segment and no multiplier
    if T:
        t2 = reg(u1[:T], "t2")
        prod3 = reg(dsp_mul(rd.data.d, t2), "prod3")
    else:
        prod3 = 0
    c0_3 = reg(rd.data.c0, "c0_3")
    neg3, clamped3 = reg(neg2, "neg3"), reg(clamped2, "clamped3")
    # 4: f = c0 * 2**T + d * t at G+T fraction bits, exact; it is at most 1.0 = 2**(G+T)
    # (the interpolation stays between two samples), G+T+1 bits. Round half up (the
    # magnitude is >= 0, so that is ties away from zero) by R = G+T-F bits to F+1 bits,
    # then apply the sign: -y(a) == y(-a) exactly.
    R = p.round_bits
    s = Signal(unsigned(p.table_frac + T + 1), name=f"{prefix}_s")
    m.d.comb += s.eq((c0_3 << T) + prod3)
    r = Signal(unsigned(F + 1), name=f"{prefix}_r")  # in [0, 2**F]
    m.d.comb += r.eq((s + (1 << (R - 1))) >> R if R else s)
    y = Mux(neg3, -r, r)  # signed F+2 bits, in [-2**F, 2**F]
    return reg(y, "y4", signed(W)), reg(clamped3, "clamped4")
