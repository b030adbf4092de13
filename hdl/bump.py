"""Bump engine: N' = N + A (du, dv), the perturbation read from a four-bank bump map."""

from amaranth.hdl import Cat, Module, Mux, Signal, signed, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from hdl.pipeline import StallPipeline, dsp_mul
from hdl.texture_sampler import (
    FILTER_STAGES,
    bilinear_fetch,
    map_read_port,
    round_half_away,
    state_layout,
    wrap_coordinate,
)
from model.bump import MATRIX_FIELDS, NORMAL_FIELDS, BumpParams

__all__ = ["BUMP_LATENCY", "BumpEngine"]

#: Clocks from the fragment to N': 1 coordinate, 5 read and filter (D registered),
#: 1 matrix products, 1 sums, 1 rounding and saturation.
BUMP_LATENCY = 1 + FILTER_STAGES + 3


class BumpEngine(wiring.Component):
    """Bump mapping, N' = N + A (du, dv)^T with (du, dv) from a bump map.

    The contract (addressing, filtering, the one rounding, saturation, memory
    organisation) and the measured error are documented in ``model/bump.py``; the unit
    is bit-exact with ``bump_model``.

    Parameters
    ----------
    coord_width, coord_frac : int
        Format of s and t (default 18, 13: TEXCOORD S4.13).
    map_width, map_height : int
        Bump-map texels, powers of two in [2, 2**(coord_frac - 1)] (default 256 x 256).
    subtexel_bits : int
        Most bilinear weight bits, in [1, 5] (default 5); Wb = min(subtexel_bits,
        coord_frac - log2(max(map_width, map_height))).
    vector_frac, matrix_frac : int
        F of N and N' (S1.F) and M of A (S1.M), each in [8, 16] (default 14, 14).

    Members
    -------
    i : ``In(stream.Signature(StructLayout({"s", "t": signed(coord_width),
        "nx", "ny", "nz": signed(F+2), "a00", "a10", "a20", "a01", "a11", "a21":
        signed(M+2), "material": unsigned(3)})))``
        Every code is legal (the map wraps; N' saturates).
    o : ``Out(stream.Signature(StructLayout({"nx", "ny", "nz": signed(F+2),
        "bump_clamped": unsigned(1)})))``
        N' in S1.F, each component saturated to [-2, 2 - 2**-F]; ``bump_clamped`` = 1
        when any of them saturated. A material without a bump map passes N unchanged
        with ``bump_clamped`` = 0.
    state : ``In(ArrayLayout(StructLayout({"enable": 1, "bilinear": 1}), 8))``
        Per-frame table, row = material index: the material has a bump map; bilinear (1)
        or nearest (0). Read as a fragment enters (stage 0).
    banks : ``Out(map_read_port(A, 16)).array(4)``, A = log2(map_width * map_height / 4)
        The four parity banks' read ports: bank px + 2 py holds the texels (i, j) with
        i mod 2 = px, j mod 2 = py at address Cat(i >> 1, j >> 1); word du | dv << 8
        (int8 each; ``model.bump.bump_banks``). ``en`` is the pipeline enable, so the
        read data holds while the unit is stalled.

    Latency 9 clocks (1 coordinate; 2 bank read; 3 x products; 4 x sums; 5 y products;
    6 y sums D; 7 a x D; 8 sums; 9 rounding, saturation, N for no bump map);
    throughput one fragment per clock when ``o`` is not stalled.
    Resources: twelve multipliers: filter 4 of 9 x Wb and 2 of (9 + Wb) x Wb (signed x
    unsigned: 9x5 and 14x5 at the defaults, in the fabric: ``hdl.pipeline.product``;
    six MULT18X18D in all), matrix 6 of (M + 2) x (8 + 2 Wb) signed
    (16x18); three (M + 11 + 2 Wb)-bit sums of three terms (35 bits: the two products,
    then N above the G - F low bits) and their rounding;
    no ROM; the map is 4 banks of W H / 4 words x 16 bits outside the unit
    (1,048,576 bits at 256 x 256).
    """

    latency = BUMP_LATENCY

    def __init__(self, *, coord_width=18, coord_frac=13, map_width=256, map_height=256,
                 subtexel_bits=5, vector_frac=14, matrix_frac=14):
        self.params = BumpParams(coord_width=coord_width, coord_frac=coord_frac,
                                 map_width=map_width, map_height=map_height,
                                 subtexel_bits=subtexel_bits, vector_frac=vector_frac,
                                 matrix_frac=matrix_frac)
        p = self.params
        vec = signed(p.vector_format.width)
        self.input_layout = data.StructLayout(
            {"s": signed(p.coord_width), "t": signed(p.coord_width)}
            | dict.fromkeys(NORMAL_FIELDS, vec)
            | dict.fromkeys(MATRIX_FIELDS, signed(p.matrix_format.width))
            | {"material": unsigned(3)})
        self.output_layout = data.StructLayout(
            dict.fromkeys(NORMAL_FIELDS, vec) | {"bump_clamped": unsigned(1)})
        self.state_layout = state_layout()
        super().__init__({
            "i": In(stream.Signature(self.input_layout)),
            "o": Out(stream.Signature(self.output_layout)),
            "state": In(self.state_layout),
            "banks": Out(map_read_port(p.addr_bits, p.word_bits)).array(4),
        })

    def elaborate(self, platform):
        m = Module()
        p = self.params
        W = p.weight_bits
        pipe = StallPipeline(m, self.i, self.o, self.latency)
        pay = self.i.payload
        mat = self.state[pay.material]

        # 1: texel coordinates and weights, nearest or bilinear per material
        iu, fu = wrap_coordinate(m, pay.s, frac=p.coord_frac, size_bits=p.nx,
                                 weight_bits=W, bilinear=mat.bilinear, name="s")
        jv, fv = wrap_coordinate(m, pay.t, frac=p.coord_frac, size_bits=p.ny,
                                 weight_bits=W, bilinear=mat.bilinear, name="t")
        i1, j1 = pipe.reg(iu, name="i1"), pipe.reg(jv, name="j1")
        fx1, fy1 = pipe.reg(fu, name="fx1"), pipe.reg(fv, name="fy1")

        # 2-6: read and filter du (bits 0-7) and dv (8-15), signed: D_c exact at
        # 7 + 2 Wb fraction bits, |D_c| <= 2**(7 + 2 Wb): 8 + 2 Wb bits signed
        sums = bilinear_fetch(m, pipe, self.banks, i1, j1, fx1, fy1, nx=p.nx, ny=p.ny,
                              weight_bits=W, channels=[(0, True), (8, True)], prefix="filt")
        d6 = [pipe.reg(s, name=f"d{c}_6", shape=signed(p.perturbation_bits))
              for c, s in enumerate(sums)]
        stage6 = 1 + FILTER_STAGES
        a6 = {k: pipe.delay(getattr(pay, k), stage6, name=k) for k in MATRIX_FIELDS}

        # 7: a_rc x D_c, (M + 2) x (8 + 2 Wb) signed (16x18), exact in M + 10 + 2 Wb bits
        prod7 = {k: pipe.reg(dsp_mul(a6[k], d6[int(k[2])]), name=f"p{k[1:]}_7",
                             shape=signed(p.product_bits)) for k in MATRIX_FIELDS}
        n7 = [pipe.delay(getattr(pay, k), stage6 + 1, name=k) for k in NORMAL_FIELDS]
        enable7 = pipe.delay(mat.enable, stage6 + 1, name="enable")

        # 8: S_r = N_r 2**(G - F) + a_r0 D_0 + a_r1 D_1, exact, |S_r| <= 6: G + 4 bits.
        # N_r is added above the G - F bits it does not reach: two carry chains, the second
        # short (a three-operand sum is an adder tree in LUTs)
        sum8 = []
        for r in range(3):
            pp = Signal(signed(p.product_bits + 1), name=f"pp{r}_7")
            m.d.comb += pp.eq(prod7[f"a{r}0"] + prod7[f"a{r}1"])
            sum8.append(pipe.reg(Cat(pp[:p.round_bits], (pp >> p.round_bits) + n7[r]),
                                 name=f"sum{r}_8", shape=signed(p.sum_bits)))
        n8 = [pipe.reg(n, name=f"{k}_8") for n, k in zip(n7, NORMAL_FIELDS, strict=True)]
        enable8 = pipe.reg(enable7, name="enable8")

        # 9: the one rounding (G - F bits, ties away from zero) to F + 4 bits signed,
        # saturation to S1.F, and N itself without a bump map
        fmt = p.vector_format
        clamped = []
        for r, name in enumerate(NORMAL_FIELDS):
            rnd = round_half_away(m, sum8[r], p.round_bits, signed(fmt.width + 2),
                                  name=f"{name}_round")
            high, low = rnd > fmt.max_code, rnd < fmt.min_code
            sat = Mux(high, fmt.max_code, Mux(low, fmt.min_code, rnd))
            out = pipe.reg(Mux(enable8, sat, n8[r]), name=f"{name}_9",
                           shape=signed(fmt.width))
            m.d.comb += getattr(self.o.payload, name).eq(out)
            clamped.append(high | low)
        flag = Signal(name="clamped")
        m.d.comb += flag.eq(enable8 & (clamped[0] | clamped[1] | clamped[2]))
        m.d.comb += self.o.payload.bump_clamped.eq(pipe.reg(flag, name="bump_clamped9"))
        return m
