"""Cube-face selector and index divider: face and (sc/|ma|, tc/|ma|) of a direction."""

from amaranth.hdl import Cat, Const, Module, Mux, Signal, signed, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from hdl.pipeline import StallPipeline
from hdl.reciprocal import RECIPROCAL_LATENCY, reciprocal_stages
from model.cube_face import FACE_TABLE, CubeFaceParams

__all__ = ["CUBE_FACE_LATENCY", "CubeFaceSelector"]

#: Clocks from (vx, vy, vz) to (face, s, t, zero): magnitudes, compare, select, divider,
#: multiply (operand and product registers), shift in two steps, round.
CUBE_FACE_LATENCY = 3 + RECIPROCAL_LATENCY + 2 + 3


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

    Latency ``CUBE_FACE_LATENCY`` = 14 clocks (one carry chain, multiply or shift per
    stage, for a 200 MHz ECP5 target): 1 magnitudes, 2 compare, 3 select, 4-9 reciprocal
    of |ma|, 10-11 multiply (``pipe.mul``: operand and product registers, on ECP5 the
    DSP's own), 12 shift by a multiple of 4, 13 the rest of the shift and the clamp
    test, 14 round/clamp/sign. Throughput one vector per clock when ``o`` is
    not stalled. Every input code is legal; a coordinate whose rounded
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
        pipe = StallPipeline(m, self.i, self.o, self.latency, platform=platform)
        v = [self.i.payload.vx, self.i.payload.vy, self.i.payload.vz]

        # 1: magnitudes and signs. |v| of a signed w-bit v fits w bits unsigned:
        # |-2**(w-1)| = 2**(w-1).
        mag, sign = [], []
        for name, c in zip("xyz", v, strict=True):
            a = Signal(unsigned(w), name=f"abs_{name}")
            m.d.comb += a.eq(Mux(c < 0, -c, c))  # -c is w+1 bits; its low w bits are |c|
            mag.append(pipe.reg(a, name=f"abs_{name}1"))
            sign.append(pipe.reg(c[-1], name=f"sign_{name}1"))

        # 2: the comparisons of the magnitudes; 3: major axis, face, minors and their
        # output signs, picked by them.
        ax, ay, az = mag
        z_wins = pipe.reg((az >= ay) & (az >= ax), name="z_wins2")  # ties: z over y over x
        y_wins = pipe.reg((az < ay) | (az < ax), name="not_z2") & pipe.reg(ay >= ax,
                                                                           name="y_ge_x2")
        mag = [pipe.reg(a, name=f"abs_{n}2") for n, a in zip("xyz", mag, strict=True)]
        sign = [pipe.reg(g, name=f"sign_{n}2") for n, g in zip("xyz", sign, strict=True)]
        face = Signal(unsigned(3), name="face2")
        ma, ms, mt = (Signal(unsigned(w), name=n) for n in ("ma2", "ms2", "mt2"))
        s_neg, t_neg = Signal(name="s_neg2"), Signal(name="t_neg2")
        for code, (major, s_axis, s_flip, t_axis, t_flip) in enumerate(FACE_TABLE):
            axis_wins = (z_wins, y_wins, ~z_wins & ~y_wins)[2 - major]
            is_neg = sign[major] if code & 1 else ~sign[major]
            with m.If(axis_wins & is_neg):
                m.d.comb += [
                    face.eq(code), ma.eq(mag[major]), ms.eq(mag[s_axis]), mt.eq(mag[t_axis]),
                    # sign of sc = sign of the component, flipped where the table negates
                    s_neg.eq(sign[s_axis] ^ s_flip), t_neg.eq(sign[t_axis] ^ t_flip),
                ]
        face3, ma3 = pipe.reg(face, name="face3"), pipe.reg(ma, name="ma3")
        ms3, mt3 = pipe.reg(ms, name="ms3"), pipe.reg(mt, name="mt3")
        s_neg3, t_neg3 = pipe.reg(s_neg, name="s_neg3"), pipe.reg(t_neg, name="t_neg3")

        # 4-9: 1/|ma| ~= mant * 2**-F * 2**-shift; the side data waits alongside.
        R = RECIPROCAL_LATENCY
        mant9, shift9, zero9 = reciprocal_stages(m, pipe, ma3, p.recip, prefix="recip")
        face9 = pipe.delay(face3, R, name="face")
        ms9 = pipe.delay(ms3, R, name="ms")
        mt9 = pipe.delay(mt3, R, name="mt")
        s_neg9 = pipe.delay(s_neg3, R, name="s_neg")
        t_neg9 = pipe.delay(t_neg3, R, name="t_neg")

        # 10, 11: |minor| * mant, w x (F+1) bits unsigned -> w + F + 1 bits (18x18 -> 36):
        # the operand registers at 10, the product at 11 (pipe.mul: on ECP5 the DSP's own).
        prod_s11 = pipe.mul(ms9, mant9, name="prod_s11")
        prod_t11 = pipe.mul(mt9, mant9, name="prod_t11")
        # Rounding shift k = F + shift - C >= F - C >= 1 (shift >= 0, F >= C + 1): keep
        # k - 1, in [F - C - 1, F - C - 1 + w], so round = ((prod >> (k - 1)) + 1) >> 1.
        k_minus_1_10 = pipe.reg(shift9 + (F - C - 1), name="k_minus_1_10",
                                shape=range(F - C + w))
        k_minus_1 = pipe.reg(k_minus_1_10, name="k_minus_1_11")
        face11 = pipe.delay(face9, 2, name="face_p")
        zero11 = pipe.delay(zero9, 2, name="zero_p")
        s_neg11 = pipe.delay(s_neg9, 2, name="s_neg_p")
        t_neg11 = pipe.delay(t_neg9, 2, name="t_neg_p")

        # 12: the product shifted by the multiple of 4 in k - 1 (the DSP's outputs feed
        # one short multiplexer);
        # 13: x = prod >> (k - 1), the rest of the shift (0..3), and the clamp,
        # x > 2**(C+1), i.e. (x + 1) >> 1 > 1.0 (no carry chain); only the low C + 3
        # bits of x are kept (what the rounding keeps depends on nothing above);
        # 14: round to nearest (ties away: magnitudes), clamp to 1.0, then the sign, so
        # rounding is symmetric: |s| = min((x + 1) >> 1, 1.0); (x + 1) >> 1 and its
        # negation ~((x - 1) >> 1) side by side, the sign and the clamp pick.
        # A zero vector has zero minors: s, t are 0.
        one = 1 << C
        coarse = Cat(Const(0, 2), k_minus_1[2:])
        fine12 = pipe.reg(k_minus_1[:2], name="fine12")

        def coordinate(prod, neg, name):
            c12 = pipe.reg(prod >> coarse, name=f"{name}_c12", shape=unsigned(len(prod)))
            x = Signal(unsigned(len(prod)), name=f"{name}_x12")
            m.d.comb += x.eq(c12 >> fine12)
            hi, lo = x[C + 1:], x[:C + 1]
            clamp13 = pipe.reg((hi[1:] != 0) | (hi[0] & (lo != 0)), name=f"{name}_clamp13")
            x13 = pipe.reg(x[:C + 3], name=f"{name}_x13")
            neg13 = pipe.delay(neg, 2, name=f"{name}_neg")
            pos = Signal(unsigned(C + 1), name=f"{name}_pos")
            m.d.comb += pos.eq((x13[:C + 2] + 1) >> 1)
            negv = Signal(signed(C + 2), name=f"{name}_negv")
            m.d.comb += negv.eq(~((x13 - 1) >> 1))
            out = Mux(clamp13, Mux(neg13, -one, one), Mux(neg13, negv, pos))
            return pipe.reg(out, name=f"{name}14", shape=signed(C + 2))

        s14 = coordinate(prod_s11, s_neg11, "s")
        t14 = coordinate(prod_t11, t_neg11, "t")
        face14 = pipe.delay(face11, 3, name="face_r")
        zero14 = pipe.delay(zero11, 3, name="zero_r")
        m.d.comb += [self.o.payload.face.eq(face14), self.o.payload.s.eq(s14),
                     self.o.payload.t.eq(t14), self.o.payload.zero.eq(zero14)]
        return m
