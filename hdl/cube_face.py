"""Cube-face selector and index divider: face and (sc/|ma|, tc/|ma|) of a direction."""

from amaranth.hdl import Module, Mux, Signal, signed, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from hdl.pipeline import StallPipeline, dsp_mul
from hdl.reciprocal import RECIPROCAL_LATENCY, reciprocal_stages
from model.cube_face import FACE_TABLE, CubeFaceParams

__all__ = ["CUBE_FACE_LATENCY", "CubeFaceSelector"]

#: Clocks from (vx, vy, vz) to (face, s, t, zero): select, divider, multiply, round.
CUBE_FACE_LATENCY = 1 + RECIPROCAL_LATENCY + 1 + 1


class CubeFaceSelector(wiring.Component):
    """Cube-map face and face coordinates of a direction, by the OpenGL table.

    The contract (face table, tie rule z over y over x, rounding, saturation) and the
    measured error are documented in ``model/cube_face.py``; this unit is bit-exact with
    ``cube_face_model``.

    Parameters
    ----------
    in_width : int
        Bits w of each signed input component, in [4, 18] (default 18, ``RAY_MANT``).
    coord_frac : int
        Fraction bits C of ``s`` and ``t`` (S1.C, C + 2 bits), in [4, 16] (default 14,
        ``FACE_COORD``).
    recip_frac, recip_index_bits, recip_guard_bits : int or None
        The reciprocal divider's F (in [C + 1, 17], default 17), K and guard bits
        (defaults min(9, w - 1) and 5, see :class:`model.cube_face.CubeFaceParams`).

    Members
    -------
    i : ``In(stream.Signature(StructLayout({"vx", "vy", "vz": signed(w)})))``
        The direction, integer codes (any common scale; only ratios matter).
    o : ``Out(stream.Signature(StructLayout({"face": unsigned(3), "s": signed(C+2),
        "t": signed(C+2), "zero": unsigned(1)})))``
        ``face`` 0 +X, 1 -X, 2 +Y, 3 -Y, 4 +Z, 5 -Z; ``s``, ``t`` in S1.C, in
        [-1.0, 1.0] (codes [-2**C, 2**C]); ``zero`` set only for the zero vector, which
        gives face +Z and s = t = 0.

    Latency ``CUBE_FACE_LATENCY`` = 9 clocks: 1 abs/compare/select, 6 reciprocal of
    |ma|, 1 multiply, 1 shift/round/clamp/sign. Throughput one vector per clock when
    ``o`` is not stalled. Every input code is legal; a coordinate whose rounded
    magnitude exceeds 1.0 (the reciprocal a little high) saturates to 1.0.

    Resources at the defaults: three multipliers, the reciprocal's 14x8 and two 18x18
    unsigned (|minor| * mant); the reciprocal's 512 x 36-bit ROM (19,456 bits); three
    18-bit magnitude units and three comparators, the reciprocal's 18-bit leading-zero
    counter and barrel shifter, and two 36-bit variable right shifters.
    """

    latency = CUBE_FACE_LATENCY

    def __init__(self, *, in_width=18, coord_frac=14, recip_frac=17, recip_index_bits=None,
                 recip_guard_bits=None):
        self.params = CubeFaceParams(in_width=in_width, coord_frac=coord_frac,
                                     recip_frac=recip_frac, recip_index_bits=recip_index_bits,
                                     recip_guard_bits=recip_guard_bits)
        p = self.params
        self.input_layout = data.StructLayout({
            "vx": signed(p.in_width), "vy": signed(p.in_width), "vz": signed(p.in_width)})
        self.output_layout = data.StructLayout({
            "face": unsigned(3),
            "s": signed(p.coord_frac + 2),
            "t": signed(p.coord_frac + 2),
            "zero": unsigned(1),
        })
        super().__init__({
            "i": In(stream.Signature(self.input_layout)),
            "o": Out(stream.Signature(self.output_layout)),
        })

    def elaborate(self, platform):
        m = Module()
        p = self.params
        w, C, F = p.in_width, p.coord_frac, p.recip_frac
        pipe = StallPipeline(m, self.i, self.o, self.latency)
        v = [self.i.payload.vx, self.i.payload.vy, self.i.payload.vz]

        # 1: magnitudes, major axis, face, minors and their output signs.
        # |v| of a signed w-bit v fits w bits unsigned: |-2**(w-1)| = 2**(w-1).
        mag = []
        for name, c in zip("xyz", v, strict=True):
            a = Signal(unsigned(w), name=f"abs_{name}")
            m.d.comb += a.eq(Mux(c < 0, -c, c))  # -c is w+1 bits; its low w bits are |c|
            mag.append(a)
        ax, ay, az = mag
        z_wins = (az >= ay) & (az >= ax)  # ties: z over y over x
        y_wins = ~z_wins & (ay >= ax)
        face = Signal(unsigned(3), name="face0")
        ma, ms, mt = (Signal(unsigned(w), name=n) for n in ("ma0", "ms0", "mt0"))
        s_neg, t_neg = Signal(name="s_neg0"), Signal(name="t_neg0")
        for code, (major, s_axis, s_flip, t_axis, t_flip) in enumerate(FACE_TABLE):
            axis_wins = (z_wins, y_wins, ~z_wins & ~y_wins)[2 - major]
            is_neg = v[major][-1] if code & 1 else ~v[major][-1]
            with m.If(axis_wins & is_neg):
                m.d.comb += [
                    face.eq(code), ma.eq(mag[major]), ms.eq(mag[s_axis]), mt.eq(mag[t_axis]),
                    # sign of sc = sign of the component, flipped where the table negates
                    s_neg.eq(v[s_axis][-1] ^ s_flip), t_neg.eq(v[t_axis][-1] ^ t_flip),
                ]
        face1, ma1 = pipe.reg(face, name="face1"), pipe.reg(ma, name="ma1")
        ms1, mt1 = pipe.reg(ms, name="ms1"), pipe.reg(mt, name="mt1")
        s_neg1, t_neg1 = pipe.reg(s_neg, name="s_neg1"), pipe.reg(t_neg, name="t_neg1")

        # 2-7: 1/|ma| ~= mant * 2**-F * 2**-shift; the side data waits alongside.
        mant7, shift7, zero7 = reciprocal_stages(m, pipe, ma1, p.recip, prefix="recip")
        face7 = pipe.delay(face1, RECIPROCAL_LATENCY, name="face")
        ms7 = pipe.delay(ms1, RECIPROCAL_LATENCY, name="ms")
        mt7 = pipe.delay(mt1, RECIPROCAL_LATENCY, name="mt")
        s_neg7 = pipe.delay(s_neg1, RECIPROCAL_LATENCY, name="s_neg")
        t_neg7 = pipe.delay(t_neg1, RECIPROCAL_LATENCY, name="t_neg")

        # 8: |minor| * mant, w x (F+1) bits unsigned -> w + F + 1 bits (18x18 -> 36).
        prod_s8 = pipe.reg(dsp_mul(ms7, mant7), name="prod_s8")
        prod_t8 = pipe.reg(dsp_mul(mt7, mant7), name="prod_t8")
        # Rounding shift k = F + shift - C >= F - C >= 1 (shift >= 0, F >= C + 1): keep
        # k - 1, in [F - C - 1, F - C - 1 + w], so round = ((prod >> (k - 1)) + 1) >> 1.
        k_minus_1 = pipe.reg(shift7 + (F - C - 1), name="k_minus_1_8",
                             shape=range(F - C + w))
        face8, zero8 = pipe.reg(face7, name="face8"), pipe.reg(zero7, name="zero8")
        s_neg8, t_neg8 = pipe.reg(s_neg7, name="s_neg8"), pipe.reg(t_neg7, name="t_neg8")

        # 9: round to nearest (ties away: magnitudes), clamp to 1.0, then the sign, so
        # rounding is symmetric. A zero vector has zero minors: products and s, t are 0.
        one = 1 << C

        def coordinate(prod, neg, name):
            half_up = Signal(unsigned(len(prod) + 1), name=f"{name}_half_up")
            m.d.comb += half_up.eq((prod >> k_minus_1) + 1)
            rounded = half_up >> 1  # an exact value is <= 1.0; the clamp is saturation
            mag_c = Signal(unsigned(C + 1), name=f"{name}_mag")
            m.d.comb += mag_c.eq(Mux(rounded > one, one, rounded))
            return pipe.reg(Mux(neg, -mag_c, mag_c), name=f"{name}9", shape=signed(C + 2))

        s9 = coordinate(prod_s8, s_neg8, "s")
        t9 = coordinate(prod_t8, t_neg8, "t")
        face9, zero9 = pipe.reg(face8, name="face9"), pipe.reg(zero8, name="zero9")
        m.d.comb += [self.o.payload.face.eq(face9), self.o.payload.s.eq(s9),
                     self.o.payload.t.eq(t9), self.o.payload.zero.eq(zero9)]
        return m
