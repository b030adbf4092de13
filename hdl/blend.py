"""Colour blending: texture and environment modes, exact, rounded once to 8 bits."""

from amaranth.hdl import Module, Mux, Signal, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from hdl.lighting import MATERIAL_LAYOUT, record_mux
from hdl.pipeline import StallPipeline, product_stages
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

#: Clocks from the fragment to its 8-bit colour at the default widths (``Blend.latency``
#: has it for any).
BLEND_LATENCY = 12


def blend_product_stages(params: BlendParams) -> tuple[int, int, int]:
    """Clocks of the first products (b' C and reflectivity e), of the X t and of the
    L w limb products: 2 where each is a MULT18X18D, 3 where one is an adder tree (an
    operand of 5 to 7 bits)."""
    F = params.color_frac
    first = max(product_stages(F + 1, F + 1), product_stages(WEIGHT_BITS, 8))
    xt = max(product_stages(bits, 8) for _, bits in params.bc_limbs)
    wl = max(product_stages(bits, WEIGHT_BITS) for _, bits in params.lit_limbs)
    return first, xt, wl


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

    Pipeline (K = 2F + 11; w = 2**11 in "add", 2**11 - reflectivity in "mix"; at most
    one carry chain between two registers; every product ``StallPipeline.product``)::

        1      input register; the material's reflectivity; b' = decal ? 1.0 : base
        2-3    X = b' * C (exact, 2F+2 bits), reflectivity * e            6 DSP
               (2: 255 spec, w; 4: reflectivity e + 2**10, the rounding's half)
        4-6    X * t as limbs of X (17 + 2F-15 bits) by t, 8 bits          3 DSP
               (the 7x8 limbs: adder trees of three levels)
        7      X t = hi << 17 + lo (2F+10 bits)
        8      L = X t + (255 spec) << F = 255 lit 2**2F (2F+11 bits)
        9-10   L * w as limbs of L (17 + 2F-6 bits) by w, 12 bits          6 DSP
        11     w L = hi << 17 + lo (2F+22 bits)
        12     Y + 2**(K-1) = w L + (reflectivity e + 2**10) << 2F, exact; its bits
               from K up, saturated at 255 (an OR of the bits above 8)

    (Stage numbers at the default F = 11; a product of other widths takes 2 or 3
    clocks, ``blend_product_stages``.)

    Latency 5 + the three products' clocks: 12 at the defaults (``BLEND_LATENCY``),
    12 to 14 at other widths; throughput one result per clock when ``o`` is not
    stalled.
    Resources at the defaults: 18 multipliers, 3 x 12x12, 3 x 17x8, 3 x 7x8, 3 x 12x8,
    3 x 17x12, 3 x 16x12 unsigned (``BlendParams.multipliers``; 15 at F = 6, 21 at
    F = 16), of which the 7x8 are built in the fabric (``hdl.pipeline.product``): 15
    MULT18X18D; no ROM; 44-bit adders. One datapath serves every mode: "add" multiplies L
    by w = 2**11 (the identity, shifted), "decal" feeds 1.0 to the base operand.
    """

    #: At the default widths; an instance has its own (``5 + sum(product_stages)``).
    latency = BLEND_LATENCY

    def __init__(self, *, color_frac=11):
        self.params = BlendParams(color_frac=color_frac)
        self.product_stages = blend_product_stages(self.params)
        self.latency = 5 + sum(self.product_stages)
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
        pipe = StallPipeline(m, self.i, self.o, self.latency, platform=platform)
        reg = pipe.reg
        rec = record_mux(self.materials, self.i.payload.material)
        # 1: input register, the material's reflectivity and modes; decal replaces the
        # base operand by 1.0 (2**F fits the F+1-bit operand), so X = C
        v1 = {k: reg(self.i.payload[k], name=f"{k}1") for k in INPUT_FIELDS
              if not k.startswith("base_")}
        b1 = {c: reg(Mux(rec.texture_mode, 1 << F, self.i.payload[f"base_{c}"]),
                     name=f"b{c}1", shape=unsigned(F + 1)) for c in CHANNELS}
        refl1 = reg(rec.reflectivity, name="refl1")
        # w = 2**11 - reflectivity in [0, 2**11] for a legal code (12 bits)
        mix1 = reg(rec.environment_mode, name="mix1")
        # 2: w, its subtraction a clock after the material's record is chosen
        w2 = reg(Mux(mix1, WEIGHT_ONE - refl1, WEIGHT_ONE), name="w2",
                 shape=unsigned(WEIGHT_BITS))
        P0, PX, PW = self.product_stages
        w8 = pipe.delay(w2, 1 + P0 + PX, name="w")  # stages 3-8: waits for L
        for c, out in zip(CHANNELS, OUTPUT_FIELDS, strict=True):
            # 2-3: b' * C exact, (F+1)x(F+1); reflectivity * e, 12x8; (2) 255 spec,
            # F+9 bits
            x3 = pipe.product(b1[c], v1[f"c{c}"], name=f"bc{c}", stages=P0,
                              shape=unsigned(p.bc_bits))
            re3 = pipe.product(refl1, v1[f"e{c}"], name=f"re{c}", stages=P0)
            s2 = reg((v1[f"spec_{c}"] << 8) - v1[f"spec_{c}"], name=f"s{c}2",
                     shape=unsigned(F + 9))
            t3 = pipe.delay(v1[f"t{c}"], P0, name=f"t{c}")
            # 4: the rounding's half, 2**(K-1) = 2**10 2**2F, added to reflectivity e
            reh4 = reg(re3 + (1 << (K - 1 - 2 * F)), name=f"reh{c}4")
            # 4-6: X * t by limbs of X (each operand <= 18 bits)
            parts6 = [(lsb, pipe.product(x3[lsb:lsb + bits], t3, name=f"xt{c}_{lsb}",
                                         stages=PX))
                      for lsb, bits in p.bc_limbs]
            # 7: X t, exact (2F+10 bits)
            xt7 = reg(sum((v << lsb for lsb, v in parts6[1:]), parts6[0][1]), name=f"xt{c}7",
                      shape=unsigned(p.bc_bits + 8))
            s7 = pipe.delay(s2, P0 + PX, name=f"s{c}")
            # 8: L = 255 lit 2**2F < 2**(2F+11)
            lit8 = reg(xt7 + (s7 << F), name=f"lit{c}8", shape=unsigned(p.lit_bits))
            # 9-10: L * w by limbs of L (17 x 12 bits each)
            parts10 = [(lsb, pipe.product(lit8[lsb:lsb + bits], w8, name=f"wl{c}_{lsb}",
                                          stages=PW))
                       for lsb, bits in p.lit_limbs]
            # 11: w L <= 2**11 L < 2**(2F+22)
            wl11 = reg(sum((v << lsb for lsb, v in parts10[1:]), parts10[0][1]),
                       name=f"wl{c}11", shape=unsigned(p.y_bits))
            reh11 = pipe.delay(reh4, 2 + PX + PW, name=f"reh{c}")  # stages 5-11
            # 12: Y + 2**(K-1) = w L + (reflectivity e + 2**10) 2**2F, exact (one bit
            # above Y's); its bits from K up are Y rounded half up (Y >= 0: ties away
            # from zero), at most 2**11: saturated at 255 by an OR of the bits above 8
            y = Signal(unsigned(p.y_bits + 1), name=f"y{c}12")
            m.d.comb += y.eq(wl11 + (reh11 << (2 * F)))
            r = y[K:]
            m.d.comb += self.o.payload[out].eq(
                reg(Mux(r[8:].any(), 255, r[:8]), name=f"{out}12", shape=unsigned(8)))
        return m
