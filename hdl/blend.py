"""Colour blending: base * T * C + spec + reflectivity * Env, exact, rounded once to 8 bits."""

from amaranth.hdl import Module, Mux, Signal, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from hdl.lighting import MATERIAL_LAYOUT
from hdl.pipeline import StallPipeline, dsp_mul
from model.blend import CHANNELS, INPUT_FIELDS, OUTPUT_FIELDS, REFLECTIVITY, BlendParams
from model.lighting import MATERIALS

__all__ = ["BLEND_LATENCY", "Blend"]

#: Clocks from the fragment to its 8-bit colour.
BLEND_LATENCY = 6


class Blend(wiring.Component):
    """The colour blending unit (pipeline.md step 6).

    The contract, the exact arithmetic and the widths are documented in
    ``model/blend.py``; the model there is bit-exact to this unit.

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
        can drive both units); only ``reflectivity`` (COLOR UQ1.11) is read.

    Pipeline::

        1  input register; reflectivity of the material
        2  X = base * C (exact, 2F+2 bits), reflectivity * e, 255 spec     6 DSP
        3  X * t as two limbs of X (17 + 2F-15 bits) by t, 8 bits           6 DSP
        4  X t = hi << 17 + lo; (255 spec) << F + (refl e) << (2F-11)
        5  Y = 255 colour 2**2F, exact
        6  (Y + 2**(2F-1)) >> 2F, saturated at 255

    Latency 6 clocks; throughput one result per clock when ``o`` is not stalled.
    Resources at the defaults: 12 multipliers, 3 x 12x12, 3 x 17x8, 3 x 7x8, 3 x 12x8
    unsigned (``BlendParams.multipliers``); no ROM; 33-bit adders.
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
        pipe = StallPipeline(m, self.i, self.o, self.latency)
        reg = pipe.reg
        # 1: input register and the material's reflectivity
        v1 = {k: reg(self.i.payload[k], name=f"{k}1") for k in INPUT_FIELDS}
        refl1 = reg(self.materials[self.i.payload.material].reflectivity, name="refl1")
        for c, out in zip(CHANNELS, OUTPUT_FIELDS, strict=True):
            # 2: base * C exact, (F+1)x(F+1); reflectivity * e, 12x8; 255 spec, F+9 bits
            x2 = reg(dsp_mul(v1[f"base_{c}"], v1[f"c{c}"]), name=f"x{c}2",
                     shape=unsigned(p.bc_bits))
            re2 = reg(dsp_mul(refl1, v1[f"e{c}"]), name=f"re{c}2")
            s2 = reg((v1[f"spec_{c}"] << 8) - v1[f"spec_{c}"], name=f"s{c}2",
                     shape=unsigned(F + 9))
            t2 = reg(v1[f"t{c}"], name=f"t{c}2")
            # 3: X * t by limbs of X (each operand <= 18 bits); the other terms aligned
            parts3 = [(lsb, reg(dsp_mul(x2[lsb:lsb + bits], t2), name=f"xt{c}_{lsb}_3"))
                      for lsb, bits in p.limbs]
            add3 = reg((s2 << F) + (re2 << (2 * F - REFLECTIVITY.frac)), name=f"add{c}3",
                       shape=unsigned(p.y_bits))
            # 4: X t, exact (2F+10 bits)
            xt4 = reg(sum((v << lsb for lsb, v in parts3[1:]), parts3[0][1]), name=f"xt{c}4",
                      shape=unsigned(p.bc_bits + 8))
            add4 = reg(add3, name=f"add{c}4")
            # 5: Y = 255 colour 2**2F < 2**(2F+11)
            y5 = reg(xt4 + add4, name=f"y{c}5", shape=unsigned(p.y_bits))
            # 6: round half up (Y >= 0: ties away from zero), saturate at 255
            r = Signal(unsigned(p.y_bits - 2 * F + 1), name=f"r{c}5")
            m.d.comb += r.eq((y5 + (1 << (2 * F - 1))) >> (2 * F))
            m.d.comb += self.o.payload[out].eq(
                reg(Mux(r > 255, 255, r), name=f"{out}6", shape=unsigned(8)))
        return m
