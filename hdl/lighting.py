"""Lighting stage: OpenGL per-light lighting ("directphong") or VISA reflectance cubes."""

from amaranth.hdl import Array, Cat, Const, Module, Mux, Signal, Value, signed, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from hdl.formats import round_shift, saturate
from hdl.normalize import NORMALIZE_LATENCY, normalize_stages
from hdl.phong import PHONG_LATENCY, phong_stages
from hdl.pipeline import StallPipeline, dsp_mul
from hdl.reciprocal import RECIPROCAL_LATENCY, leading_zeros, reciprocal_stages
from model.formats import COLOR, VECTOR, Fixed
from model.lighting import (
    ACC_BITS,
    ACC_FRAC,
    ATT,
    COS,
    INPUT_FORMATS,
    LIGHT_FIELDS,
    LIGHTS,
    MATERIAL_FIELDS,
    MATERIALS,
    OPERAND,
    OUTPUT_FIELDS,
    Q_FORMAT,
    LightingParams,
)

#: The accumulators' format, UQ8.20 (``model/lighting.py``: ACC_BITS, ACC_FRAC).
_ACC = Fixed(ACC_BITS, ACC_FRAC, False)

__all__ = ["LIGHTING_LATENCY", "LIGHT_LAYOUT", "MATERIAL_LAYOUT", "Lighting", "record_layout"]

#: Register stages of the lighting pipeline (a pixel's result leaves LIGHTING_LATENCY +
#: K - 1 enabled clocks after it was accepted, K = its rounds).
LIGHTING_LATENCY = 40


def record_layout(fields: dict) -> data.StructLayout:
    """A state record's layout from a field table of ``model/lighting.py``."""
    def shape(fmt):
        return signed(fmt.width) if fmt.signed else unsigned(fmt.width)
    return data.StructLayout({k: shape(fmt) if n == 1 else data.ArrayLayout(shape(fmt), n)
                              for k, (fmt, n) in fields.items()})


def record_mux(records, index) -> data.View:
    """``records[index]`` for a variable ``index`` (records: an array view or a list of
    record views), as a multiplexer of whole records.

    Why not ``records[index]``: on an array view Amaranth selects by shifting the whole
    array (hundreds of bits) by ``index`` times the record width, which Verilator
    evaluates as a wide shift at every clock; a one-of-n multiplexer is the same logic
    for synthesis and cheap in simulation. The multiplexer has an input for every value
    ``index`` can take (past the last record: the last one again; no caller forms one),
    so that it is a full case: Verilator would otherwise see a latch."""
    index = Value.cast(index)
    n = len(records)
    return Array(records[min(k, n - 1)] for k in range(max(n, 1 << len(index))))[index]


#: One material record (see ``model/lighting.py`` for the fields and their formats).
MATERIAL_LAYOUT = record_layout(MATERIAL_FIELDS)
#: One light record.
LIGHT_LAYOUT = record_layout(LIGHT_FIELDS)


class _End:
    """A stream end that only carries the handshake (the pipeline's own view)."""

    def __init__(self, name):
        self.valid = Signal(name=f"{name}_valid")
        self.ready = Signal(name=f"{name}_ready")


class _Carry:
    """A value and its delayed copies, registered once per stage as needed."""

    def __init__(self, pipe, value, stage: int, name: str):
        self.pipe, self.name = pipe, name
        self.stages = {stage: value}

    def at(self, stage: int):
        last = max(self.stages)
        if stage not in self.stages:
            if stage < last:
                raise ValueError(f"{self.name} is not kept at stage {stage}")
            value = self.stages[last]
            for k in range(last + 1, stage + 1):
                value = self.pipe.reg(value, name=f"{self.name}_{k}")
                self.stages[k] = value
        return self.stages[stage]


class Lighting(wiring.Component):
    """The lighting stage: base and specular colour of each fragment.

    The semantics (pipeline.md "Shading semantics" step 5, both modes), every format,
    the per-frame state records, the arithmetic and the rounding are documented in
    ``model/lighting.py``; the model there is bit-exact to this unit, cycle by cycle
    through :class:`model.lighting.LightingCycleModel`.

    Parameters
    ----------
    light_channels : int
        C, parallel light channels, 1, 2, 4 or 8 (default 2).
    vec_frac : int
        Fraction bits of the unit vectors and of the DirectPhong base, in [14, 16]
        (default 16).
    norm_index_bits : int
        rsqrt table segments per octave (log2) of the three normalisers (default 8).

    Members
    -------
    i : ``In(stream.Signature(StructLayout({...})))``
        ``nx, ny, nz`` signed(16) VECTOR; ``rx, ry, rz`` signed(18) RAY_MANT; ``px, py,
        pz`` signed(18) POSITION; ``material`` unsigned(3); ``dr, dg, db, sr, sg, sb``
        unsigned(8). Every code is legal (the most negative N' code is clamped by the
        normaliser, documented in ``model/normalize.py``).
    o : ``Out(stream.Signature(StructLayout({"base_r", ..., "spec_b": unsigned(12)})))``
        COLOR UQ1.11, saturating at 4095.
    materials : ``In(ArrayLayout(MATERIAL_LAYOUT, 8))``
    lights : ``In(ArrayLayout(LIGHT_LAYOUT, 8))``
    global_ambient : ``In(ArrayLayout(unsigned(12), 3))``
    mode : ``In(1)``, 0 directphong, 1 reflectance.
        The per-frame state (``model.lighting.state_records`` gives the port values of a
        state dict). It must not change while fragments are in the stage.

    Schedule. Light record l belongs to channel l mod C. In each clock ("round") every
    channel works on one slot: an enabled light takes one slot, a spot light two
    (phase 0 computes its spot factor c^e with the channel's one DirectPhong unit and
    leaves it in a register; phase 1, the next clock, computes diff, the specular term
    and the colours and multiplies the spot factor in). So a pixel takes K = max(1, max
    over channels of its slots) clocks: the first stage holds the pixel for K enabled
    clocks, issuing one round per clock, with ``i.ready`` low for the first K - 1. The
    rounds' contributions are summed over the channels and accumulated over the rounds;
    only the last round leaves as an output. Throughput one pixel per K clocks (K = 1:
    one per clock) when ``o`` is not stalled; latency LIGHTING_LATENCY + K - 1 = 39 + K
    enabled clocks. K at C = 2: 8 local lights 4 clocks, 4 spot lights 4, 1 or 2 local
    lights 1; reflectance mode always 1.

    Pipeline (stage: what; DSPs at the defaults)::

        1       issue: pixel register, round counter, slot (light, phase) per channel
        1-13    N^ = N'/|N'|, R^ = R/|R| (normalisers, S1.16)            7 + 7
        2       L = Lpos - P (local) or Lpos (directional), 19 bits
        2-14    L^, |L|, |L|^2 per channel (normaliser with length)      8 / channel
        15-17   L^.N^, L^.R^ (phase 1) or L^.S (phase 0)                 6 / channel
        15-18   k1|L|, k2|L|^2 (shift, saturate), q = k0 + T1 + T2      2 / channel
        18      diff, the DirectPhong x and n, spot cone compare
        19-20   q normalised to 24 bits
        19-31   x^n (DirectPhong): spec or spot factor                   4 / channel
        21-26   1/Q (reciprocal divider)                                 1 / channel
        27      att = 1/q in UQ4.14 (1.0 for directional lights)
        32      f = att * spot (spot factor register of phase 0)         1 / channel
        33      f diff, f spec, f * light ambient                       5 / channel
        34      f diff * light diffuse, f spec * light specular         6 / channel
        35      sum over the channels
        36      accumulate over the rounds (saturating, UQ8.20)
        37      round to the UQ4.14 operands
        38      * material ambient, diffuse, specular                    9
        39      + emission
        40      round and saturate to COLOR

    Resources at the defaults (C = 2): 89 multipliers, every operand at most 18 bits
    (``LightingParams.multiplier_count``: 23 shared, the N' and R normalisers 7 each and
    the 9 material products; 33 per channel: L normaliser 8, attenuation 2 + reciprocal
    1, dot products 6, DirectPhong 4, f, f diff, f spec 3, light colours 9); C = 1: 56,
    C = 4: 155, C = 8: 287. ROM (``LightingParams.rom_bits``) 154,112 bits: two shared
    normaliser tables of 18,944 bits and per channel a normaliser table (18,944), the
    DirectPhong tables (19,712) and the reciprocal table (19,456). Pipeline registers
    carry the fragment's cube colours (48 bits) and indices to stage 35-37; the state
    is read through multiplexers indexed by the light and material indices.
    """

    latency = LIGHTING_LATENCY

    def __init__(self, *, light_channels=2, vec_frac=16, norm_index_bits=8):
        self.params = LightingParams(light_channels=light_channels, vec_frac=vec_frac,
                                     norm_index_bits=norm_index_bits)
        self.input_layout = data.StructLayout({
            k: signed(f.width) if f.signed else unsigned(f.width)
            for k, f in INPUT_FORMATS.items()})
        self.output_layout = data.StructLayout(dict.fromkeys(OUTPUT_FIELDS,
                                                             unsigned(COLOR.width)))
        super().__init__({
            "i": In(stream.Signature(self.input_layout)),
            "o": Out(stream.Signature(self.output_layout)),
            "materials": In(data.ArrayLayout(MATERIAL_LAYOUT, MATERIALS)),
            "lights": In(data.ArrayLayout(LIGHT_LAYOUT, LIGHTS)),
            "global_ambient": In(data.ArrayLayout(unsigned(COLOR.width), 3)),
            "mode": In(1),
        })

    def elaborate(self, platform):
        m = Module()
        p = self.params
        C = p.light_channels
        L = self.latency
        pi, po = _End("pipe_i"), _End("pipe_o")
        pipe = StallPipeline(m, pi, po, L)
        reg = pipe.reg

        def carry(value, stage, name):
            return _Carry(pipe, value, stage, name)

        # ---- schedule: per channel, the active slots and their ranks (state only)
        lights, mats = self.lights, self.materials
        directphong = self.mode == 0
        slots = []  # per channel: list of (active, rank, t, spot phase)
        counts = []
        for c in range(C):
            rank = Const(0, range(p.max_rounds + 1))
            chan = []
            for t in range(p.lights_per_channel):
                light = lights[c + C * t]
                for spot_phase in (1, 0):
                    act = Signal(name=f"act{c}_{t}_{spot_phase}")
                    cond = light.enabled & directphong
                    m.d.comb += act.eq(cond & light.spot if spot_phase else cond)
                    r = Signal(range(p.max_rounds + 1), name=f"rank{c}_{t}_{spot_phase}")
                    m.d.comb += r.eq(rank)
                    chan.append((act, r, t, spot_phase))
                    rank = r + act
            cnt = Signal(range(p.max_rounds + 1), name=f"count{c}")
            m.d.comb += cnt.eq(rank)
            slots.append(chan)
            counts.append(cnt)
        # K = max(1, max_c count_c), a chain of compares
        rounds = Signal(range(1, p.max_rounds + 1), name="rounds")
        k_max = Const(1, range(1, p.max_rounds + 1))
        for c, cnt in enumerate(counts):
            nxt = Signal(range(p.max_rounds + 1), name=f"kmax{c}")
            m.d.comb += nxt.eq(Mux(cnt > k_max, cnt, k_max))
            k_max = nxt
        m.d.comb += rounds.eq(k_max)

        # ---- 1: issue. The pixel stays in stage 1 for K enabled clocks.
        pay1 = Signal(self.input_layout, name="pay1")
        round1 = Signal(range(p.max_rounds), name="round1")
        last1 = round1 == rounds - 1
        repeat = pipe.valid[0] & ~last1
        m.d.comb += [pi.valid.eq(repeat | self.i.valid),
                     self.i.ready.eq(pipe.en & ~repeat)]
        with m.If(pipe.en):
            m.d.sync += round1.eq(Mux(repeat, round1 + 1, 0))
            with m.If(~repeat):
                m.d.sync += pay1.eq(self.i.payload)
        first = carry(round1 == 0, 1, "first")
        last = carry(last1, 1, "last")
        # output handshake: only last rounds are outputs; others leave silently
        m.d.comb += [self.o.valid.eq(po.valid & last.at(L)),
                     po.ready.eq(self.o.ready | ~last.at(L))]
        mat = carry(pay1.material, 1, "mat")

        # ---- shared normalisers, from stage 1 to 13 (then one more register)
        nh = normalize_stages(m, pipe, [pay1.nx, pay1.ny, pay1.nz], p.norm_n, prefix="nrm_n")
        rh = normalize_stages(m, pipe, [pay1.rx, pay1.ry, pay1.rz], p.norm_r, prefix="nrm_r")
        assert NORMALIZE_LATENCY == 12
        nh14 = [reg(u, name=f"nh{a}14") for a, u in zip("xyz", nh["u"], strict=True)]
        rh14 = [reg(u, name=f"rh{a}14") for a, u in zip("xyz", rh["u"], strict=True)]

        sums = {key: [[] for _ in range(3)] for key in "ADS"}  # stage 34 terms
        for c in range(C):
            self._channel(m, pipe, c, slots[c], round1, pay1, mat, nh14, rh14, sums, carry)

        # ---- 35: sum over the channels (< C 2**25 <= 2**28)
        tot35 = {key: [reg(sum(terms[1:], terms[0]), name=f"tot{key}{j}35",
                           shape=unsigned(ACC_BITS))
                       for j, terms in enumerate(sums[key])] for key in "ADS"}
        # ---- 36: accumulate over the rounds; a pixel's rounds are consecutive here
        pay = carry(Cat(pay1.dr, pay1.dg, pay1.db, pay1.sr, pay1.sg, pay1.sb), 1, "cube")
        cube35 = pay.at(35)
        acc36 = {}
        for key in "ADS":
            acc36[key] = []
            for j in range(3):
                if key == "A":  # global ambient, UQ1.11 -> UQ.20
                    init = self.global_ambient[j] << (ACC_FRAC - COLOR.frac)
                else:  # reflectance mode: the cube colour x/255 in UQ1.16 -> UQ.20
                    x = cube35[8 * (j + (3 if key == "S" else 0)):][:8]
                    init = Mux(self.mode, ((x << 8) + x + x[7]) << (ACC_FRAC - 16), 0)
                acc = Signal(unsigned(ACC_BITS), name=f"acc{key}{j}36")
                total = Signal(unsigned(ACC_BITS + 1), name=f"accsum{key}{j}35")
                m.d.comb += total.eq(Mux(first.at(35), init, acc) + tot35[key][j])
                clamped, _ = saturate(m, total, _ACC, f"accsat{key}{j}35")
                with m.If(pipe.en & pipe.valid[34]):
                    m.d.sync += acc.eq(clamped)
                acc36[key].append(acc)
        # ---- 37: operands, rounded to UQ4.14 and saturated
        sh = ACC_FRAC - OPERAND.frac
        op37 = {key: [reg(saturate(m, round_shift(a, sh), OPERAND, f"op{key}{j}36")[0],
                          name=f"op{key}{j}37") for j, a in enumerate(acc36[key])]
                for key in "ADS"}
        # ---- 38: the material products (12 x 18 unsigned)
        mrec = record_mux(mats, mat.at(37))
        pa38 = [reg(dsp_mul(mrec.ambient[j], op37["A"][j]), name=f"pa{j}38") for j in range(3)]
        pd38 = [reg(dsp_mul(mrec.diffuse[j], op37["D"][j]), name=f"pd{j}38") for j in range(3)]
        ps38 = [reg(dsp_mul(mrec.specular[j], op37["S"][j]), name=f"ps{j}38") for j in range(3)]
        em38 = [reg(mrec.emission[j], name=f"em{j}38") for j in range(3)]
        # ---- 39: base = emission + ambient A + diffuse D, exact at 25 fraction bits.
        # Emission has no bits below OPERAND.frac: added above them, it is a short second
        # chain (as one three-operand sum Yosys builds an adder tree in LUTs)
        b39 = []
        for j in range(3):
            ad = Signal(unsigned(COLOR.width + OPERAND.width + 1), name=f"ad{j}38")
            m.d.comb += ad.eq(pa38[j] + pd38[j])
            b39.append(reg(Cat(ad[:OPERAND.frac], ad[OPERAND.frac:] + em38[j]), name=f"b{j}39",
                           shape=unsigned(COLOR.width + OPERAND.width + 2)))
        s39 = [reg(ps38[j], name=f"s{j}39") for j in range(3)]
        # ---- 40: round half up to COLOR, saturate
        for j, ch in enumerate("rgb"):
            for name, v in ((f"base_{ch}", b39[j]), (f"spec_{ch}", s39[j])):
                out = reg(saturate(m, round_shift(v, OPERAND.frac), COLOR, f"{name}39")[0],
                          name=f"{name}40")
                m.d.comb += self.o.payload[name].eq(out)
        return m

    def _channel(self, m, pipe, c, chan, round1, pay1, mat, nh14, rh14, sums, carry):
        """Channel ``c``: its slot at stage 1, then everything up to the stage-34 terms."""
        p = self.params
        C, V = p.light_channels, p.vec_frac
        reg = pipe.reg
        pre = f"ch{c}"
        lights, mats = self.lights, self.materials
        # ---- 1: this round's slot: the active position whose rank is the round
        hit_any = Signal(name=f"{pre}_slot1")
        t1 = Signal(range(p.lights_per_channel), name=f"{pre}_t1")
        sp1 = Signal(name=f"{pre}_sp1")  # the spot phase (phase 0) of a spot light
        hits = []
        for act, rank, t, spot_phase in chan:
            hits.append((act & (rank == round1), t, spot_phase))
        m.d.comb += hit_any.eq(Cat(*(h for h, _, _ in hits)).any())
        t_bits = [Cat(*(h & ((t >> b) & 1) for h, t, _ in hits)).any()
                  for b in range(len(t1))]
        m.d.comb += [t1.eq(Cat(*t_bits)),
                     sp1.eq(Cat(*(h for h, _, sph in hits if sph)).any())]
        # record index l = c + C t: its low bits are the constant c
        cb = (C - 1).bit_length()
        li1 = Cat(Const(c, cb), t1) if cb else t1
        li = carry(li1, 1, f"{pre}_li")
        sv = carry(hit_any, 1, f"{pre}_sv")
        sp = carry(sp1, 1, f"{pre}_sp")

        # this channel's records, by t alone: a multiplexer on the whole index would
        # have its constant bits optimised out of the case into a partial one
        chan_lights = [lights[c + C * t] for t in range(p.lights_per_channel)]

        def rec(stage):
            return record_mux(chan_lights, li.at(stage)[cb:])

        # ---- 2: L = Lpos - P (19 bits: the difference of two 18-bit codes) or the
        # directional light's VECTOR code
        r1 = rec(1)
        lv2 = [reg(Mux(r1.directional, r1.position[j], r1.position[j] - pos),
                   name=f"{pre}_l{a}2", shape=signed(p.norm_l.width))
               for j, (a, pos) in enumerate(zip("xyz", (pay1.px, pay1.py, pay1.pz),
                                                strict=True))]
        # ---- 2-14: L^ (S1.V), |L| and |L|^2
        ln = normalize_stages(m, pipe, lv2, p.norm_l, prefix=f"{pre}_nrm_l")
        lh = ln["u"]
        # ---- 15: dot-product terms, 18 x 18 signed; phase 0 dots L^ with the spot
        # direction S (S1.14, aligned to S1.V), phase 1 with R^
        r14 = rec(14)
        sp14 = sp.at(14)
        other = [Mux(sp14, Cat(Const(0, V - VECTOR.frac), r14.spot_direction[j]).as_signed(),
                     rh14[j]) for j in range(3)]
        pn15 = [reg(dsp_mul(lh[j], nh14[j]), name=f"{pre}_pn{j}15") for j in range(3)]
        pa15 = [reg(dsp_mul(lh[j], other[j].as_signed()), name=f"{pre}_pa{j}15")
                for j in range(3)]
        # attenuation terms: k1_mant x len_mant and k2_mant x sq_mant, 16 x 18 unsigned;
        # right shifts r = shift - exponent (r <= 0: the term saturates q)
        p1_15 = reg(dsp_mul(r14.k1_mant, ln["len_mant"]), name=f"{pre}_p1_15")
        p2_15 = reg(dsp_mul(r14.k2_mant, ln["sq_mant"]), name=f"{pre}_p2_15")
        r1_15 = reg(r14.k1_shift - ln["len_exp"], name=f"{pre}_r1_15", shape=signed(8))
        r2_15 = reg(r14.k2_shift - ln["sq_exp"], name=f"{pre}_r2_15", shape=signed(8))
        # ---- 16: partial sums of the dots; the shifted terms with one rounding bit
        pn16 = [reg(pn15[0] + pn15[1], name=f"{pre}_pn01_16"), reg(pn15[2], name=f"{pre}_pn2_16")]
        pa16 = [reg(pa15[0] + pa15[1], name=f"{pre}_pa01_16"), reg(pa15[2], name=f"{pre}_pa2_16")]
        tw = p1_15.shape().width + 1
        t16, sat16 = [], []
        for k, (prod, r) in enumerate(((p1_15, r1_15), (p2_15, r2_15))):
            t16.append(reg(((prod << 1) >> r.as_unsigned()[:6])[:tw], name=f"{pre}_t{k}16",
                           shape=unsigned(tw)))
            sat16.append(reg((r <= 0) & (prod != 0), name=f"{pre}_sat{k}16"))
        # ---- 17: dots exact at 2V fraction bits; T1 + T2 rounded. (t + 1) >> 1 is
        # (t >> 1) + t[0]: the two low bits are carry-ins, T1's here and T2's in q, not
        # two incrementers
        dn17 = reg(pn16[0] + pn16[1], name=f"{pre}_dn17", shape=signed(2 * V + 6))
        da17 = reg(pa16[0] + pa16[1], name=f"{pre}_da17", shape=signed(2 * V + 6))
        t17 = reg((t16[0] >> 1) + (t16[1] >> 1) + t16[0][0], name=f"{pre}_t17",
                  shape=unsigned(tw))
        tc17 = reg(t16[1][0], name=f"{pre}_tc17")
        sat17 = reg(sat16[0] | sat16[1], name=f"{pre}_sat17")
        # ---- 18: diff, the DirectPhong operands, the cone compare; q
        # Every use of a dot d (c = -dS or dR, dN) reads only hi = d >> (V - 1) and
        # whether d is 0: round(d / 2**V) = (hi + 1) >> 1, and the cone threshold
        # cos_cutoff 2**(2V - 15) is a multiple of 2**(V - 1). So c is negated at hi's width,
        # -d >> (V - 1) = ~(d >> (V - 1)) + (d's low V - 1 bits all 0), and the chains
        # span V + 8 bits, not 2V + 7.
        r17 = rec(17)
        sp17 = sp.at(17)
        hw = 2 * V + 7 - (V - 1)
        ahi = Signal(signed(hw), name=f"{pre}_ahi17")
        chi = Signal(signed(hw), name=f"{pre}_chi17")
        m.d.comb += [ahi.eq(da17 >> (V - 1)),
                     chi.eq(Mux(sp17, ~ahi, ahi) + (sp17 & ~da17[:V - 1].any()))]

        def unit(hi, nonzero, name):  # clamp(round(d / 2**V), 0, 1.0) in UQ1.V; and d > 0
            pos = Signal(name=f"{pre}_{name}_pos")
            m.d.comb += pos.eq(~hi[-1] & nonzero)
            # for d > 0: round(d / 2**V) > 2**V iff hi > 2**(V + 1)
            over = hi[V + 2:].any() | (hi[V + 1] & hi[:V + 1].any())
            r = Signal(unsigned(V + 1), name=f"{pre}_{name}_r")
            m.d.comb += r.eq((hi[:V + 2] + 1) >> 1)
            return Mux(pos, Mux(over, 1 << V, r), 0), pos

        xval, _ = unit(chi, da17.any(), "x")
        x18 = reg(xval, name=f"{pre}_x18", shape=unsigned(V + 1))
        n18 = reg(Mux(sp17, r17.spot_exponent, record_mux(mats, mat.at(17)).shininess),
                  name=f"{pre}_n18")
        cone18 = reg((chi >> (V + 1 - COS.frac)) >= r17.spot_cos_cutoff, name=f"{pre}_cone18")
        dval, dpos = unit(dn17 >> (V - 1), dn17.any(), "d")
        diff18 = reg(dval, name=f"{pre}_diff18", shape=unsigned(V + 1))
        dpos18 = reg(dpos, name=f"{pre}_dpos18")
        qsum = Signal(unsigned(tw + 2), name=f"{pre}_qsum17")
        m.d.comb += qsum.eq(r17.k0 + t17 + tc17)
        qsat, _ = saturate(m, qsum, Q_FORMAT, f"{pre}_qsat17")
        q18 = reg(Mux(sat17, Q_FORMAT.max_code, qsat), name=f"{pre}_q18")
        # ---- 19-31: x^n, the specular term (phase 1) or the spot factor (phase 0)
        y31, _ = phong_stages(m, pipe, x18, n18, p.phong, prefix=f"{pre}_phong")
        assert 18 + PHONG_LATENCY == 31
        # ---- 19, 20: q normalised to the divider's 24 bits (the top bit set, q > 0)
        lz19 = reg(leading_zeros(m, q18, name=f"{pre}_qlz18"), name=f"{pre}_qlz19")
        q19 = reg(q18, name=f"{pre}_q19")
        drop = Q_FORMAT.width - p.recip.width
        qn20 = reg((q19 << lz19)[drop:Q_FORMAT.width], name=f"{pre}_qn20",
                   shape=unsigned(p.recip.width))
        lz = carry(lz19, 19, f"{pre}_qlz")
        # ---- 21-26: 1/Q = mant 2**-17 2**-shift; Q is normalised (or 0) already
        mant26, shift26, zero26 = reciprocal_stages(m, pipe, qn20, p.recip,
                                                    prefix=f"{pre}_recip", normalized=True)
        assert 20 + RECIPROCAL_LATENCY == 26
        # ---- 27: att = mant 2**e, e = lz + offset - shift: e >= 1 saturates (mant >=
        # 2**17); else round(mant >> -e), -e <= 24 + 5
        ne = Signal(signed(8), name=f"{pre}_ne26")
        m.d.comb += ne.eq(shift26 - lz.at(26) - p.att_exp_offset)
        att_r = (((mant26 << 1) >> ne.as_unsigned()[:5]) + 1) >> 1
        att27 = reg(Mux(rec(26).directional, 1 << ATT.frac,
                        Mux(zero26 | (ne < 0), ATT.max_code, att_r)),
                    name=f"{pre}_att27", shape=unsigned(ATT.width))
        att31 = pipe.delay(att27, 4, name=f"{pre}_att")
        # ---- 32: the spot factor. A spot light's phase-0 slot leaves its c^e (or 0
        # outside the cone) in spot_prev as it moves on; its phase-1 slot is right
        # behind it (the next enabled clock) and reads it here.
        sp31 = sp.at(31)
        cone31 = pipe.delay(cone18, 13, name=f"{pre}_cone")
        spot_prev = Signal(unsigned(16), name=f"{pre}_spot_prev")
        with m.If(pipe.en & pipe.valid[30] & sp31):
            m.d.sync += spot_prev.eq(Mux(cone31, y31, 0))
        spot31 = Mux(rec(31).spot, spot_prev, 1 << 15)
        live31 = sv.at(31) & ~sp31
        f32 = reg(Mux(live31, round_shift(dsp_mul(att31, spot31), 15), 0),
                  name=f"{pre}_f32", shape=unsigned(ATT.width))
        spec32 = reg(Mux(pipe.delay(dpos18, 13, name=f"{pre}_dpos"), y31, 0),
                     name=f"{pre}_spec32")
        diff32 = pipe.delay(diff18, 14, name=f"{pre}_diff")
        # ---- 33: f diff, f spec (UQ4.14), f * light ambient (UQ.20)
        sh = ATT.frac + COLOR.frac - ACC_FRAC
        r32 = rec(32)
        fd33 = reg(round_shift(dsp_mul(f32, diff32), V), name=f"{pre}_fd33",
                   shape=unsigned(ATT.width))
        fs33 = reg(round_shift(dsp_mul(f32, spec32), 15), name=f"{pre}_fs33",
                   shape=unsigned(ATT.width))
        a33 = [reg(round_shift(dsp_mul(f32, r32.ambient[j]), sh),
                   name=f"{pre}_a{j}33") for j in range(3)]
        # ---- 34: f diff * light diffuse, f spec * light specular
        r33 = rec(33)
        for j in range(3):
            sums["A"][j].append(reg(a33[j], name=f"{pre}_a{j}34"))
            sums["D"][j].append(reg(round_shift(dsp_mul(fd33, r33.diffuse[j]), sh),
                                    name=f"{pre}_d{j}34"))
            sums["S"][j].append(reg(round_shift(dsp_mul(fs33, r33.specular[j]), sh),
                                    name=f"{pre}_s{j}34"))
