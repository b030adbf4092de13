"""Colour blending: texture and environment modes, exact, rounded once to 8 bits."""

from amaranth.hdl import Module, Mux, Signal, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from hdl.lighting import MATERIAL_LAYOUT, record_mux
from hdl.pipeline import StallPipeline, product
from model.blend import (
    CHANNELS,
    INPUT_FIELDS,
    OUTPUT_FIELDS,
    WEIGHT_BITS,
    WEIGHT_ONE,
    BlendParams,
)
from model.lighting import MATERIALS

__all__ = ["BLEND_LATENCY", "Blend"]

#: Clocks from the fragment to its 8-bit colour.
BLEND_LATENCY = 9


class Blend(wiring.Component):
    """The colour blending unit (pipeline.md step 6, with per-material modes).

    The contract, the modes ("modulate"/"decal" texture, "add"/"mix" environment), the
    exact arithmetic and the widths are documented in ``model/blend.py``; the model
    there is bit-exact to this unit.

    Parameters
    ----------
    color_frac : int
        F, fraction bits of base, spec and the vertex colour (UQ1.F), in [6, 16]
        (default 11: ``COLOR``).

    Members
    -------
    i : ``In(stream.Signature(StructLayout({...})))``
        ``base_r, base_g, base_b, spec_r, spec_g, spec_b``: unsigned(F+1), UQ1.F;
        ``tr, tg, tb``: unsigned(8), x/255; ``cr, cg, cb``: unsigned(F+1), UQ1.F;
        ``er, eg, eb``: unsigned(8), x/255; ``material``: unsigned(3). Every code is
        legal: colours above 1.0 are meaningful (a base above 1 dimmed by T), and the
        sum saturates.
    o : ``Out(stream.Signature(StructLayout({"red", "green", "blue": unsigned(8)})))``
        round(255 clamp(colour, 0, 1)), ties upwards: correctly rounded for every input.
    materials : ``In(ArrayLayout(MATERIAL_LAYOUT, 8))``
        The per-frame material records of ``hdl/lighting.py`` (the same state signal
        drives both units); read: ``reflectivity`` (COLOR UQ1.11, [0, 1]; a code above
        2**11 is out of range: the model rejects it, here the "mix" weight wraps
        modulo 2**12), ``texture_mode`` (1 bit: 0 modulate, 1 decal) and
        ``environment_mode`` (1 bit: 0 add, 1 mix).

    Pipeline (K = 2F + 11; w = 2**11 in "add", 2**11 - reflectivity in "mix")::

        1  input register; the material's reflectivity, w; b' = decal ? 1.0 : base
        2  X = b' * C (exact, 2F+2 bits), reflectivity * e, 255 spec       6 DSP
        3  X * t as limbs of X (17 + 2F-15 bits) by t, 8 bits               6 DSP
        4  X t = hi << 17 + lo (2F+10 bits)
        5  L = X t + (255 spec) << F = 255 lit 2**2F (2F+11 bits)
        6  L * w as limbs of L (17 + 2F-6 bits) by w, 12 bits               6 DSP
        7  w L = hi << 17 + lo (2F+22 bits)
        8  Y = w L + (reflectivity e) << 2F = 255 colour 2**K, exact
        9  (Y + 2**(K-1)) >> K, saturated at 255

    Latency 9 clocks; throughput one result per clock when ``o`` is not stalled.
    Resources at the defaults: 18 multipliers, 3 x 12x12, 3 x 17x8, 3 x 7x8, 3 x 12x8,
    3 x 17x12, 3 x 16x12 unsigned (``BlendParams.multipliers``; 15 at F = 6, 21 at
    F = 16), of which the 7x8 are built in the fabric (``hdl.pipeline.product``): 15
    MULT18X18D; no ROM; 44-bit adders. One datapath serves every mode: "add" multiplies L
    by w = 2**11 (the identity, shifted), "decal" feeds 1.0 to the base operand.
    """

    latency = BLEND_LATENCY

    def __init__(self, *, color_frac=11):
        self.params = BlendParams(color_frac=color_frac)
        self.input_layout = data.StructLayout({
            k: unsigned(f.width) for k, f in self.params.input_formats.items()})
        self.output_layout = data.StructLayout(dict.fromkeys(OUTPUT_FIELDS, unsigned(8)))
        super().__init__({
            "i": In(stream.Signature(self.input_layout)),
            "o": Out(stream.Signature(self.output_layout)),
            "materials": In(data.ArrayLayout(MATERIAL_LAYOUT, MATERIALS)),
        })

    def elaborate(self, platform):
        m = Module()
        p = self.params
        F = p.color_frac
        K = p.shift
        pipe = StallPipeline(m, self.i, self.o, self.latency)
        reg = pipe.reg
        rec = record_mux(self.materials, self.i.payload.material)
        # 1: input register, the material's reflectivity and weight; decal replaces the
        # base operand by 1.0 (2**F fits the F+1-bit operand), so X = C
        v1 = {k: reg(self.i.payload[k], name=f"{k}1") for k in INPUT_FIELDS
              if not k.startswith("base_")}
        b1 = {c: reg(Mux(rec.texture_mode, 1 << F, self.i.payload[f"base_{c}"]),
                     name=f"b{c}1", shape=unsigned(F + 1)) for c in CHANNELS}
        refl1 = reg(rec.reflectivity, name="refl1")
        # w = 2**11 - reflectivity in [0, 2**11] for a legal code (12 bits)
        w1 = reg(Mux(rec.environment_mode, WEIGHT_ONE - rec.reflectivity, WEIGHT_ONE),
                 name="w1", shape=unsigned(WEIGHT_BITS))
        w5 = pipe.delay(w1, 4, name="w")  # stages 2-5: waits for L
        for c, out in zip(CHANNELS, OUTPUT_FIELDS, strict=True):
            # 2: b' * C exact, (F+1)x(F+1); reflectivity * e, 12x8; 255 spec, F+9 bits
            x2 = reg(product(m, b1[c], v1[f"c{c}"], name=f"bc{c}_1"), name=f"x{c}2",
                     shape=unsigned(p.bc_bits))
            re2 = reg(product(m, refl1, v1[f"e{c}"], name=f"re{c}_1"), name=f"re{c}2")
            s2 = reg((v1[f"spec_{c}"] << 8) - v1[f"spec_{c}"], name=f"s{c}2",
                     shape=unsigned(F + 9))
            t2 = reg(v1[f"t{c}"], name=f"t{c}2")
            # 3: X * t by limbs of X (each operand <= 18 bits)
            parts3 = [(lsb, reg(product(m, x2[lsb:lsb + bits], t2, name=f"xt{c}_{lsb}_2"),
                                name=f"xt{c}_{lsb}_3"))
                      for lsb, bits in p.bc_limbs]
            s3 = reg(s2, name=f"s{c}3")
            # 4: X t, exact (2F+10 bits)
            xt4 = reg(sum((v << lsb for lsb, v in parts3[1:]), parts3[0][1]), name=f"xt{c}4",
                      shape=unsigned(p.bc_bits + 8))
            s4 = reg(s3, name=f"s{c}4")
            # 5: L = 255 lit 2**2F < 2**(2F+11)
            lit5 = reg(xt4 + (s4 << F), name=f"lit{c}5", shape=unsigned(p.lit_bits))
            # 6: L * w by limbs of L (17 x 12 bits each)
            parts6 = [(lsb, reg(product(m, lit5[lsb:lsb + bits], w5, name=f"wl{c}_{lsb}_5"),
                                name=f"wl{c}_{lsb}_6"))
                      for lsb, bits in p.lit_limbs]
            # 7: w L <= 2**11 L < 2**(2F+22)
            wl7 = reg(sum((v << lsb for lsb, v in parts6[1:]), parts6[0][1]), name=f"wl{c}7",
                      shape=unsigned(p.y_bits))
            # 8: Y = w L + (reflectivity e) 2**2F < 2**(2F+22), exact
            re7 = pipe.delay(re2, 5, name=f"re{c}")  # stages 3-7
            y8 = reg(wl7 + (re7 << (2 * F)), name=f"y{c}8", shape=unsigned(p.y_bits))
            # 9: round half up (Y >= 0: ties away from zero), saturate at 255; the
            # rounded value is at most 2**11 (12 bits)
            r = Signal(unsigned(p.y_bits - K + 1), name=f"r{c}8")
            m.d.comb += r.eq((y8 + (1 << (K - 1))) >> K)
            m.d.comb += self.o.payload[out].eq(
                reg(Mux(r > 255, 255, r), name=f"{out}9", shape=unsigned(8)))
        return m
