"""Lighting stage: OpenGL per-light lighting ("directphong") or VISA reflectance cubes."""

from amaranth.hdl import Array, Cat, Const, Module, Mux, Shape, Signal, Value, signed, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from hdl.formats import round_shift, saturate
from hdl.normalize import NORMALIZE_LATENCY, normalize_stages
from hdl.phong import PHONG_LATENCY, phong_stages
from hdl.pipeline import StallPipeline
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
    OUTPUT_CREDITS,
    OUTPUT_FIELDS,
    Q_FORMAT,
    STATE_SCHEDULE_LEVELS,
    STATE_SCRUB_LEVELS,
    STATE_SETTLE,
    STATE_TABLE_CLOCKS,
    LightingParams,
)

#: The accumulators' format, UQ8.20 (``model/lighting.py``: ACC_BITS, ACC_FRAC).
_ACC = Fixed(ACC_BITS, ACC_FRAC, False)

__all__ = ["LIGHTING_LATENCY", "LIGHT_LAYOUT", "MATERIAL_LAYOUT", "Lighting", "record_layout"]

#: Register stages of the lighting pipeline (a pixel's last round leaves them
#: LIGHTING_LATENCY + K - 1 clocks after the pixel was accepted, K = its rounds; its
#: result is at ``o`` two clocks later, through the output FIFO).
LIGHTING_LATENCY = 52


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


def state_table(m, values, index, label):
    """``values[index]`` (a combinational read) from a table of its own in LUT RAM that
    holds a copy of ``values`` (the state ports, which hold still while pixels are in
    the stage), for a variable ``index``.

    Why: read by a multiplexer of the state, the index copy's fanout to the
    multiplexer's LUTs, which sit by the state's registers anywhere on the die, was the
    stage's limit, read after read (7.4 of 8.5 ns routing at 401b622). A LUT RAM sits by
    the register that takes its word. The table is written all the time by a scrub of
    its own: a counter, then a tree of multiplexers with a register after each level
    (4:1 first, then 2:1: STATE_SCRUB_LEVELS = 2 for 8 records; the selects the
    counter's delayed bits), then the write: STATE_SCRUB_LEVELS + 1 clocks from a value
    to its word, and a table follows the ports STATE_TABLE_CLOCKS behind. (With the
    multiplexer in one level the scrub was the limit: 101.7 and 99.6 MHz on seeds 1 and
    2.) Every value must have the same shape; past the last value (an index no caller
    forms) the last one again."""
    n = len(values)
    bits = max(1, (n - 1).bit_length())
    shape = Shape.cast(Value.cast(values[0]).shape())
    level = [Value.cast(values[min(k, n - 1)]) for k in range(1 << bits)]
    # the counters of all tables are alike: kept, or Yosys shares one
    addr = Signal(bits, name=f"{label}_scrub", attrs={"keep": 1})
    m.d.sync += addr.eq(addr + 1)
    low, depth = 0, 0
    while len(level) > 1:
        radix = 4 if low == 0 and len(level) >= 4 else 2
        sel = addr[low:low + (radix - 1).bit_length()]
        nxt = []
        for j in range(0, len(level), radix):
            r = Signal(shape, name=f"{label}_scrub{depth + 1}_{j // radix}")
            m.d.sync += r.eq(Array(level[j:j + radix])[sel])
            nxt.append(r)
        later = Signal(bits, name=f"{label}_scrub_addr{depth + 1}", attrs={"keep": 1})
        m.d.sync += later.eq(addr)
        level, addr = nxt, later
        low += (radix - 1).bit_length()
        depth += 1
    assert depth <= STATE_SCRUB_LEVELS and (1 << bits) <= max(LIGHTS, MATERIALS), (label, n)
    table = Memory(shape=shape, depth=1 << bits, init=[])
    m.submodules[f"{label}_table"] = table
    write = table.write_port()
    read = table.read_port(domain="comb")
    m.d.comb += [write.addr.eq(addr), write.data.eq(level[0]), write.en.eq(1),
                 read.addr.eq(index)]
    return read.data


def indexed_read(m, pipe, records, name, index, label, stage, *, elements=None):
    """Field ``name`` of ``records[index]`` in a register of stage ``stage``, where
    ``index`` is the record index at stage ``stage - 2``: this read's own copy of the
    index (``keep``: Yosys would merge the copies) at ``stage - 1`` addresses the
    field's own :func:`state_table`. (Read by a multiplexer of the state instead, behind
    the one index register that every read shared, the multiplexers' routing was the
    stage's limit, read after read: k1, the spot direction, the exponent, the light and
    material colours; then with a copy of the index per read, still, at 121.9 and 117.8
    MHz on seeds 1 and 2 of ``python -m hdl.synth --unit stage_lighting_c1 --speeds 8
    --router router2`` at 401b622.) ``elements``: an array field, read element by
    element (one table each); returns a list."""
    parts = [None] if elements is None else list(range(elements))
    index_copy = pipe.reg(index, name=f"{label}_index{stage - 1}", keep=True)
    out = []
    for j in parts:
        values = [getattr(records[k], name) if j is None else getattr(records[k], name)[j]
                  for k in range(len(records))]
        tag = f"{label}{'' if j is None else j}"
        out.append(pipe.reg(state_table(m, values, index_copy, tag), name=f"{tag}_{stage}"))
    return out[0] if elements is None else out


class _End:
    """A stream end that only carries the handshake (the pipeline's own view)."""

    def __init__(self, name):
        self.valid = Signal(name=f"{name}_valid")
        self.ready = Signal(name=f"{name}_ready")


class _Carry:
    """A value and its delayed copies, registered once per stage as needed."""

    def __init__(self, pipe, value, stage: int, name: str, keep=False):
        self.pipe, self.name, self.keep = pipe, name, keep
        self.stages = {stage: value}

    def at(self, stage: int):
        last = max(self.stages)
        if stage not in self.stages:
            if stage < last:
                raise ValueError(f"{self.name} is not kept at stage {stage}")
            value = self.stages[last]
            for k in range(last + 1, stage + 1):
                value = self.pipe.reg(value, name=f"{self.name}_{k}", keep=self.keep)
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
        state dict). It must not change while fragments are in the stage, and must be
        in place STATE_SETTLE = 9 clocks before the next fragment arrives: the schedule
        is derived from it through 6 registers, and the state tables the fields are read
        from (:func:`state_table`) hold it 10 clocks after a change, where a pixel reads
        its light's position the clock after it was taken (in ``VisaPlusCore`` a
        fragment reaches this stage at least 150 clocks after its triangle's record).
        In the first STATE_SETTLE clocks after reset ``i.ready`` is low.

    Schedule. Light record l belongs to channel l mod C. In each clock ("round") every
    channel works on one slot: an enabled light takes one slot, a spot light two
    (phase 0 computes its spot factor c^e with the channel's one DirectPhong unit and
    leaves it in a register; phase 1, the next clock, computes diff, the specular term
    and the colours and multiplies the spot factor in). So a pixel takes K = max(1, max
    over channels of its slots) clocks: the first stage holds the pixel for K clocks,
    issuing one round per clock, with ``i.ready`` low for the first K - 1. The
    rounds' contributions are summed over the channels and accumulated over the rounds;
    only the last round leaves as an output. K at C = 2: 8 local lights 4 clocks, 4
    spot lights 4, 1 or 2 local lights 1; reflectance mode always 1.

    Flow. The pipeline never stalls (``StallPipeline(credits=OUTPUT_CREDITS)``): every
    register loads at every clock, and a pixel's result goes from the last stage into
    an output FIFO of OUTPUT_CREDITS = 63 words, at ``o`` (first word fall through)
    two clocks after it was written: latency LIGHTING_LATENCY + K + 1 = 53 + K clocks
    when ``o`` is ready. A pixel is taken only while fewer than OUTPUT_CREDITS pixels
    are in the stage or its FIFO (a registered count; ``i.ready`` is a function of
    registers only), so the FIFO never overflows and ``o.ready`` reaches nothing but
    the FIFO's read side and the count. Throughput one pixel per K clocks while ``o``
    is ready (a pixel holds its credit 55 clocks at K = 1, fewer than 63); a stalled
    ``o`` fills the FIFO, then ``i.ready`` goes low. ``model.lighting.LightingCycleModel``
    is this rule, clock by clock.

    Pipeline (stage: what; DSPs at the defaults; every product ``pipe.mul``, on ECP5 a
    MULT18X18D with its input and output registers; at most one carry chain between two
    registers)::

        1       issue: pixel register, round counter, slot (light, phase) per channel
        1-14    N^ = N'/|N'|, R^ = R/|R| (normalisers, S1.16)            7 + 7
        2       L = Lpos - P and -L (local) or Lpos and -Lpos (directional), the
                slot's light position read from state tables at 1
        3-16    L^, |L|, |L|^2 per channel (normaliser with length)      8 / channel:
                |L_i| chosen by registered signs into the squares' registers at 3
        17-20   L^.N^, L^.R^ (phase 1) or L^.S (phase 0)                 6 / channel
        17-21   k1|L|, k2|L|^2 (shift in two clocks, saturate),         2 / channel
                T1 + T2; 22: q = k0 + T1 + T2 saturated
        21      c (the DirectPhong x before rounding), N.L's hi and nonzero bit;
                22: x, n, spot cone, diff
        23-35   x^n (DirectPhong): spec or spot factor                   4 / channel
        23, 24  q normalised to 24 bits
        25-30   1/Q (reciprocal divider)                                 1 / channel
        31-33   att = 1/q in UQ4.14 (1.0 for directional lights)
        36-38   f = att * spot (spot factor register of phase 0)         1 / channel
        39-41   f diff, f spec, f * light ambient                       5 / channel
        42-44   f diff * light diffuse, f spec * light specular         6 / channel
        45      sum over the channels
        46      accumulate over the rounds (saturating, UQ8.20); from 47 on only a
                pixel's last round is valid
        47      round to the UQ4.14 operands
        48, 49  * material ambient, diffuse, specular                    9
        50, 51  + emission
        52      round and saturate to COLOR

    Resources at the defaults (C = 2): 89 multipliers, every operand at most 18 bits
    (``LightingParams.multiplier_count``: 23 shared, the N' and R normalisers 7 each and
    the 9 material products; 33 per channel: L normaliser 8, attenuation 2 + reciprocal
    1, dot products 6, DirectPhong 4, f, f diff, f spec 3, light colours 9); C = 1: 56,
    C = 4: 155, C = 8: 287. ROM (``LightingParams.rom_bits``) 154,112 bits: two shared
    normaliser tables of 18,944 bits and per channel a normaliser table (18,944), the
    DirectPhong tables (19,712) and the reciprocal table (19,456). Pipeline registers
    carry indices to stage 36-38 (the cube colours, 48 bits to stage 44, and each channel's
    diffuse term, 17 clocks, wait in block RAM: ``StallPipeline.ram_delay``); the state
    is read from state tables in LUT RAM (:func:`state_table`) by the light and material
    indices: each read of a light or material field by its own copy of the index
    (:func:`indexed_read`), each axis of the light position by its own copy of the slot.
    Copies of one register that split a fanout are ``keep`` (``StallPipeline.reg``):
    each field read's index, each axis of L = Lpos - P's slot index, each of the three
    sums over the rounds' "first". The output FIFO is 63 x 72 bits of memory (a DP16KD
    pair on ECP5).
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
        pi = _End("pipe_i")
        # A pipeline that never stalls: its registers load at every clock and its
        # results wait in an output FIFO of OUTPUT_CREDITS words; a pixel is taken
        # only while fewer than that many are in the stage. With a stall enable,
        # ~o.valid | o.ready to some 14,000 register bits, the enable was the stage's
        # limit however it was copied (90.1 MHz at d719534, seed 3: o.ready to the
        # input register's load enable, 10.35 of 11.10 ns routing). Only a pixel's last
        # round is valid past the accumulators (stage 47 on): the others leave silently.
        pipe = StallPipeline(m, pi, self.o, L, platform=platform, qualify=46,
                             credits=OUTPUT_CREDITS)
        self._pipe = pipe  # for a formal bench: the valid bits, the count, the FIFO
        reg = pipe.reg

        def carry(value, stage, name, keep=False):
            return _Carry(pipe, value, stage, name, keep)

        # a pixel's first state-table read (its light position) is at stage 1, STATE_SETTLE
        # + 1 clocks or more after the state last changed
        assert STATE_SETTLE + 1 >= STATE_TABLE_CLOCKS
        # ---- schedule: per channel, the active slots and their ranks, from the state
        # alone, through STATE_SETTLE register stages that load at every clock (the
        # state's fan-in kept out of the issue stage's paths): the slots' active bits;
        # their ranks, a prefix sum over the channel's slots of log2(slots) levels
        # (Hillis-Steele: level j adds the sum 2**j slots back), one adder a level;
        # K, the largest count, as a tree of log2(C) levels of compares; K - 1
        lights, mats = self.lights, self.materials
        directphong = self.mode == 0
        slots = []  # per channel: list of (active, rank, t, spot phase)
        counts = []
        cnt_shape = unsigned(p.max_rounds.bit_length())
        levels = 1  # the register stages built, counted as they are built: the act bits
        for c in range(C):
            acts, where = [], []
            for t in range(p.lights_per_channel):
                light = lights[c + C * t]
                for spot_phase in (1, 0):
                    act = Signal(name=f"act{c}_{t}_{spot_phase}")
                    cond = light.enabled & directphong
                    m.d.sync += act.eq(cond & light.spot if spot_phase else cond)
                    acts.append(act)
                    where.append((t, spot_phase))
            prefix = [Value.cast(a) for a in acts]  # inclusive sums (a channel has >= 2 slots)
            step, prefix_levels = 1, 0
            while step < len(acts):
                prefix_levels += 1
                level = []
                for k, v in enumerate(prefix):
                    r = Signal(cnt_shape, name=f"psum{c}_{k}_{step}")
                    m.d.sync += r.eq(v + prefix[k - step] if k >= step else v)
                    level.append(r)
                prefix, step = level, 2 * step
            chan = []
            for k, (act, (t, spot_phase)) in enumerate(zip(acts, where, strict=True)):
                rank = prefix[k - 1] if k else Const(0, cnt_shape)
                chan.append((act, rank, t, spot_phase))
            slots.append(chan)
            counts.append(prefix[-1])
        levels += prefix_levels  # the same in every channel
        # K - 1 = max(1, max_c count_c) - 1: a tree of compares, a register a level
        while len(counts) > 1:
            levels += 1
            level = []
            for j in range(0, len(counts), 2):
                a, b = counts[j], counts[j + 1]
                r = Signal(cnt_shape, name=f"kmax{len(counts)}_{j // 2}")
                m.d.sync += r.eq(Mux(a > b, a, b))
                level.append(r)
            counts = level
        rounds_m1 = Signal(range(p.max_rounds), name="rounds_m1")
        rounds_m1_next = Signal.like(rounds_m1, name="rounds_m1_next")
        m.d.comb += rounds_m1_next.eq(Mux(counts[0] == 0, 0, counts[0] - 1))
        m.d.sync += rounds_m1.eq(rounds_m1_next)
        levels += 1
        assert levels == STATE_SCHEDULE_LEVELS, (levels, STATE_SCHEDULE_LEVELS)
        # (each channel's round-0 slot: a register after the ranks)
        assert 1 + prefix_levels + 1 <= STATE_SCHEDULE_LEVELS
        # no pixel before those registers hold the state's schedule and the state tables
        # the state (STATE_SETTLE, model/lighting.py)
        settling = Signal(STATE_SETTLE, name="settling")
        m.d.sync += settling.eq(Cat(Const(1, 1), settling[:-1]))
        settled = settling[-1]

        # ---- 1: issue. The pixel stays in stage 1 for K clocks.
        pay1 = Signal(self.input_layout, name="pay1")
        round1 = Signal(range(p.max_rounds), name="round1")
        # last1 = (round1 == rounds_m1) at every clock, a register from both's next
        # values: the compare before the input's load enable (pay1, some 150 bits) was
        # the stage's limit. repeat (stage 1 holds a pixel with rounds to go) =
        # valid[0] & ~last1 at every clock, a register too, from the same next values:
        # as a gate of the two it stood between valid[0] and its own next value, 3 LUT4
        # and 6.5 ns of routing through i.ready and pay1's load enable (9eee0de, seed 2)
        last1 = Signal(init=1, name="last1")
        repeat = Signal(name="repeat")
        m.d.comb += [self.i.ready.eq(pipe.credit & ~repeat & settled),
                     pi.valid.eq(repeat | (self.i.valid & self.i.ready)),
                     pipe.take.eq(self.i.valid & self.i.ready)]
        # the round stage 1 holds from the next clock on; the channels register its
        # slot at the same edge as round1 (a pixel enters stage 1 with round 0)
        round_next = Signal(range(p.max_rounds), name="round_next")
        last1_next = Signal(name="last1_next")
        m.d.comb += [round_next.eq(Mux(repeat, round1 + 1, 0)),
                     last1_next.eq(round_next == rounds_m1_next)]
        m.d.sync += [round1.eq(round_next), last1.eq(last1_next),
                     repeat.eq(pi.valid & ~last1_next)]
        self._repeat = repeat  # for a formal bench: repeat == valid[0] & ~last1
        # round1 + 2, for the channels' slot of a further round a clock ahead
        round1_plus2 = Signal(range(p.max_rounds + 2), name="round1_plus2")
        m.d.sync += round1_plus2.eq(round_next + 2)
        with m.If(~repeat):
            m.d.sync += pay1.eq(self.i.payload)
        first = carry(round1 == 0, 1, "first")
        last = carry(last1, 1, "last")
        m.d.comb += pipe.qualifier.eq(last.at(46))
        self._last = [last1, *(last.at(k) for k in range(2, 47))]  # for a formal bench
        # (kept, as the light index: a read's copy of the index would be merged with
        # the chain's register of the same stage)
        mat = carry(pay1.material, 1, "mat", keep=True)

        # ---- shared normalisers, from stage 1 to 14 (then one more register)
        nh = normalize_stages(m, pipe, [pay1.nx, pay1.ny, pay1.nz], p.norm_n, prefix="nrm_n")
        rh = normalize_stages(m, pipe, [pay1.rx, pay1.ry, pay1.rz], p.norm_r, prefix="nrm_r")
        assert NORMALIZE_LATENCY == 14
        nh16 = [pipe.delay(u, 1, name=f"nh{a}") for a, u in zip("xyz", nh["u"], strict=True)]
        rh16 = [pipe.delay(u, 1, name=f"rh{a}") for a, u in zip("xyz", rh["u"], strict=True)]

        sums = {key: [[] for _ in range(3)] for key in "ADS"}  # stage 44 terms
        for c in range(C):
            self._channel(m, pipe, c, slots[c], repeat, round1_plus2, pay1, mat, nh16, rh16, sums,
                          carry)

        # ---- 45: sum over the channels (< C 2**25 <= 2**28); beside it the reflectance
        # mode's start value, the cube colour x/255 in UQ1.16 -> UQ.20 (its own carry
        # chain, a clock before the accumulator's)
        tot45 = {key: [reg(sum(terms[1:], terms[0]), name=f"tot{key}{j}45",
                           shape=unsigned(ACC_BITS))
                       for j, terms in enumerate(sums[key])] for key in "ADS"}
        # (43 clocks of 48 bits: in block RAM, not 2,064 flip-flops on one enable)
        cube44 = pipe.ram_delay(Cat(pay1.dr, pay1.dg, pay1.db, pay1.sr, pay1.sg, pay1.sb), 43,
                                name="cube44")
        # ---- 46: accumulate over the rounds; a pixel's rounds are consecutive here
        acc46 = {}
        for key in "ADS":
            acc46[key] = []
            # each sum's own copy of "first" (kept): one register selecting for all
            # nine accumulators was the limit
            first45 = reg(first.at(44), name=f"first{key}45", keep=True)
            for j in range(3):
                if key == "A":  # global ambient, UQ1.11 -> UQ.20
                    init = self.global_ambient[j] << (ACC_FRAC - COLOR.frac)
                else:
                    x = cube44[8 * (j + (3 if key == "S" else 0)):][:8]
                    init = reg(Mux(self.mode, ((x << 8) + x + x[7]) << (ACC_FRAC - 16), 0),
                               name=f"init{key}{j}45")
                acc = Signal(unsigned(ACC_BITS), name=f"acc{key}{j}46")
                total = Signal(unsigned(ACC_BITS + 1), name=f"accsum{key}{j}45")
                m.d.comb += total.eq(Mux(first45, init, acc) + tot45[key][j])
                clamped, _ = saturate(m, total, _ACC, f"accsat{key}{j}45")
                with m.If(pipe.en & pipe.valid[44]):
                    m.d.sync += acc.eq(clamped)
                acc46[key].append(acc)
        # ---- 47: operands, rounded to UQ4.14 and saturated
        sh = ACC_FRAC - OPERAND.frac
        op47 = {key: [reg(saturate(m, round_shift(a, sh), OPERAND, f"op{key}{j}46")[0],
                          name=f"op{key}{j}47") for j, a in enumerate(acc46[key])]
                for key in "ADS"}
        # ---- 48, 49: the material products (12 x 18 unsigned). The record is chosen at
        # 46 into registers of stage 47, beside the operands: the multiplexer of the
        # state straight into the multipliers' registers was the stage's limit
        mat47 = {f: indexed_read(m, pipe, mats, f, mat.at(45), f"mat_{f}", 47, elements=3)
                 for f in ("ambient", "diffuse", "specular", "emission")}
        pa49, pd49, ps49 = ([pipe.mul(mat47[f][j], op47[key][j], name=f"p{key}{j}49")
                             for j in range(3)]
                            for f, key in (("ambient", "A"), ("diffuse", "D"),
                                           ("specular", "S")))
        em49 = [pipe.delay(mat47["emission"][j], 2, name=f"em{j}") for j in range(3)]
        # ---- 50, 51: base = emission + ambient A + diffuse D, exact at 25 fraction bits.
        # Emission has no bits below OPERAND.frac: added above them, a second, short
        # carry chain, in the next clock (as one three-operand sum Yosys builds an adder
        # tree in LUTs)
        b51 = []
        for j in range(3):
            ad50 = reg(pa49[j] + pd49[j], name=f"ad{j}50",
                       shape=unsigned(COLOR.width + OPERAND.width + 1))
            em50 = reg(em49[j], name=f"em{j}50")
            b51.append(reg(Cat(ad50[:OPERAND.frac], ad50[OPERAND.frac:] + em50),
                           name=f"b{j}51", shape=unsigned(COLOR.width + OPERAND.width + 2)))
        s51 = [pipe.delay(ps49[j], 2, name=f"s{j}51") for j in range(3)]
        # ---- 52: round half up to COLOR, saturate
        for j, ch in enumerate("rgb"):
            for name, v in ((f"base_{ch}", b51[j]), (f"spec_{ch}", s51[j])):
                out = reg(saturate(m, round_shift(v, OPERAND.frac), COLOR, f"{name}51")[0],
                          name=f"{name}52")
                m.d.comb += pipe.out[name].eq(out)
        return m

    def _channel(self, m, pipe, c, chan, repeat, round1_plus2, pay1, mat, nh16, rh16, sums,
                 carry):
        """Channel ``c``: its slot at stage 1, then everything up to the stage-44 terms."""
        p = self.params
        C, V = p.light_channels, p.vec_frac
        reg = pipe.reg
        pre = f"ch{c}"
        lights, mats = self.lights, self.materials
        # ---- 1: this round's slot (t, the spot phase, whether any), registered with the
        # round: the active position whose rank is the round. Both candidates are
        # registers and ``repeat`` only chooses: a new pixel's (round 0) a register of
        # the schedule; a further round's, round1 + 1, the register ``rep`` of the
        # clock before, which chose in its turn between the ranks' compares with
        # round1 + 2 (the round after a further round) and a register of the schedule
        # (round 1, after a new pixel). (With the compares after repeat's choice of the
        # next round, 6 LUTs from valid[0], 8.92 ns, it was seed 1's limit at e77d480;
        # with the compares with round1 + 1 in the same clock, 6 and 7 LUTs from
        # round1 + 1 to the slot's copies, 7.68 and 7.37 ns, seeds 2 and 3 at c6c92b8.)
        # The schedule's registers hold still while a pixel is in the stage.
        t1 = Signal(range(p.lights_per_channel), name=f"{pre}_t1", attrs={"keep": 1})
        tw = len(t1)
        slot_shape = data.StructLayout({"t": unsigned(tw), "spot_phase": 1, "hit": 1})

        def slot_of(round_value):
            hits = [(act & (rank == round_value), t, sph) for act, rank, t, sph in chan]
            return Cat(Cat(*(Cat(*(h & ((t >> b) & 1) for h, t, _ in hits)).any()
                             for b in range(tw))),
                       Cat(*(h for h, _, sph in hits if sph)).any(),
                       Cat(*(h for h, _, _ in hits)).any())

        first_slot = Signal(slot_shape, name=f"{pre}_round0_slot")
        second_slot = Signal(slot_shape, name=f"{pre}_round1_slot")
        m.d.sync += [first_slot.eq(slot_of(0)), second_slot.eq(slot_of(1))]
        rep = Signal(slot_shape, name=f"{pre}_slot_rep")  # slot_of(round1 + 1)
        m.d.sync += rep.eq(Mux(repeat, slot_of(round1_plus2), second_slot))
        slot = Signal(slot_shape, name=f"{pre}_slot_next")
        m.d.comb += slot.eq(Mux(repeat, rep, first_slot))
        hit_any = Signal(name=f"{pre}_slot1")
        sp1 = Signal(name=f"{pre}_sp1")  # the spot phase (phase 0) of a spot light
        m.d.sync += [hit_any.eq(slot.hit), t1.eq(slot.t), sp1.eq(slot.spot_phase)]
        # record index l = c + C t: its low bits are the constant c
        cb = (C - 1).bit_length()
        li1 = Cat(Const(c, cb), t1) if cb else t1
        li = carry(li1, 1, f"{pre}_li", keep=True)
        sv = carry(hit_any, 1, f"{pre}_sv")
        sp = carry(sp1, 1, f"{pre}_sp")

        # this channel's records, by t alone: a multiplexer on the whole index would
        # have its constant bits optimised out of the case into a partial one
        chan_lights = [lights[c + C * t] for t in range(p.lights_per_channel)]

        def field(stage, name, elements=None):
            """The slot's light record's field in a register of stage ``stage``."""
            return indexed_read(m, pipe, chan_lights, name, li.at(stage - 2)[cb:],
                                f"{pre}_{name}", stage, elements=elements)

        # ---- 1: the slot's light position (and whether the light is directional) from
        # state tables, each axis's read by its own copy of the slot index (with the
        # slot, kept: one index register drove the selects of all three, some 400 LUT
        # inputs); 2: L = Lpos - P (19 bits: the difference of two 18-bit codes) and
        # P - Lpos, or the directional light's VECTOR code Lpos and -Lpos, registered;
        # then |L| and its sign by a choice on registered sign bits, into the
        # normaliser's squares at 3. (From a multiplexer of a copy of the state, the
        # difference a clock later and the choice on its carry out in the squares'
        # clock: that clock was the limit once the field reads came from tables, 121.9
        # and 124.7 MHz at 8641db3, seeds 2 and 1. Local: |L| < 2**18, so the
        # normaliser's clamp of the most negative code never acts.)
        mags, negs = [], []
        for j, (a, pos) in enumerate(zip("xyz", (pay1.px, pay1.py, pay1.pz), strict=True)):
            t_axis = Signal.like(t1, name=f"{pre}_t1{a}", attrs={"keep": 1})
            m.d.sync += t_axis.eq(slot.t)
            lpos = state_table(m, [light.position[j] for light in chan_lights], t_axis,
                               f"{pre}_lpos{a}")
            directional = state_table(m, [light.directional for light in chan_lights],
                                      t_axis, f"{pre}_dir{a}")
            width = signed(p.norm_l.width)
            d2 = reg(lpos - pos, name=f"{pre}_l{a}2", shape=width)
            e2 = reg(pos - lpos, name=f"{pre}_nl{a}2", shape=width)
            lpos2 = reg(lpos, name=f"{pre}_lpos{a}2")
            nlpos2 = reg(-lpos, name=f"{pre}_nlpos{a}2", shape=width)
            dir2 = reg(directional, name=f"{pre}_dir{a}2")
            mags.append(Mux(dir2, Mux(lpos2 < 0, nlpos2, lpos2), Mux(d2 < 0, e2, d2)))
            negs.append(Mux(dir2, lpos2 < 0, d2 < 0))
        # ---- 3-16: L^ (S1.V), |L| and |L|^2 (the normaliser's stage 0 is stage 2)
        ln = normalize_stages(m, pipe, None, p.norm_l, prefix=f"{pre}_nrm_l",
                              magnitudes=(mags, negs))
        lh = ln["u"]
        # ---- 17, 18: dot-product terms, 18 x 18 signed; phase 0 dots L^ with the spot
        # direction S (S1.14, aligned to S1.V), phase 1 with R^ (every product here and
        # below ``pipe.mul``: on ECP5 a MULT18X18D with its input and output registers)
        sp16 = sp.at(16)
        spot_dir16 = field(16, "spot_direction", elements=3)
        other = [Mux(sp16, Cat(Const(0, V - VECTOR.frac), spot_dir16[j]).as_signed(),
                     rh16[j]) for j in range(3)]
        pn18 = [pipe.mul(lh[j], nh16[j], name=f"{pre}_pn{j}18") for j in range(3)]
        pa18 = [pipe.mul(lh[j], other[j].as_signed(), name=f"{pre}_pa{j}18")
                for j in range(3)]
        # attenuation terms: k1_mant x len_mant and k2_mant x sq_mant, 16 x 18 unsigned;
        # right shifts r = shift - exponent (r <= 0: the term saturates q)
        k1_16, k2_16 = field(16, "k1_mant"), field(16, "k2_mant")
        p1_18 = pipe.mul(k1_16, ln["len_mant"], name=f"{pre}_p1_18")
        p2_18 = pipe.mul(k2_16, ln["sq_mant"], name=f"{pre}_p2_18")
        # whether each exact product is nonzero, from its operands beside the
        # multiplier (its output's OR, out of the MULT18X18D into the saturation's
        # register, was the stage's limit at ff516b9, seed 1: 4.67 ns of routing)
        nz18 = [pipe.delay((a != 0) & (b != 0), 2, name=f"{pre}_nzt{k}")
                for k, (a, b) in enumerate(((k1_16, ln["len_mant"]), (k2_16, ln["sq_mant"])))]
        r1_18 = reg(field(17, "k1_shift") - pipe.delay(ln["len_exp"], 1, name=f"{pre}_le"),
                    name=f"{pre}_r1_18", shape=signed(8))
        r2_18 = reg(field(17, "k2_shift") - pipe.delay(ln["sq_exp"], 1, name=f"{pre}_se"),
                    name=f"{pre}_r2_18", shape=signed(8))
        # ---- 19: partial sums of the dots. The attenuation terms' right shifts by
        # r[:6] in two clocks, by r[4:6] (0, 16, 32 or 48) at 19 and by r[:4] at 20, with
        # one rounding bit: the whole shift in the clock after the multiplier's output
        # register was the stage's limit on every seed at aee2761 (8.07-8.45 ns from the
        # MULT18X18D, 6.6-7.0 of it routing). q has the clock to spare: it waited a
        # clock in a plain register before its leading-zero count.
        pn19 = [reg(pn18[0] + pn18[1], name=f"{pre}_pn01_19"), reg(pn18[2], name=f"{pre}_pn2_19")]
        pa19 = [reg(pa18[0] + pa18[1], name=f"{pre}_pa01_19"), reg(pa18[2], name=f"{pre}_pa2_19")]
        tw = p1_18.shape().width + 1
        t20, sat19 = [], []
        for k, (prod, r, nz) in enumerate(((p1_18, r1_18, nz18[0]), (p2_18, r2_18, nz18[1]))):
            shift = r.as_unsigned()[:6]
            coarse19 = reg(((prod << 1) >> Cat(Const(0, 4), shift[4:6]))[:tw],
                           name=f"{pre}_tcoarse{k}19", shape=unsigned(tw))
            fine19 = reg(shift[:4], name=f"{pre}_tfine{k}19")
            t20.append(reg(coarse19 >> fine19, name=f"{pre}_t{k}20", shape=unsigned(tw)))
            sat19.append(reg((r <= 0) & nz, name=f"{pre}_sat{k}19"))
        # ---- 20: dots exact at 2V fraction bits; 21: T1 + T2 rounded. (t + 1) >> 1 is
        # (t >> 1) + t[0]: the two low bits are carry-ins, T1's here and T2's in q, not
        # two incrementers
        dn20 = reg(pn19[0] + pn19[1], name=f"{pre}_dn20", shape=signed(2 * V + 6))
        da20 = reg(pa19[0] + pa19[1], name=f"{pre}_da20", shape=signed(2 * V + 6))
        t21 = reg((t20[0] >> 1) + (t20[1] >> 1) + t20[0][0], name=f"{pre}_t21",
                  shape=unsigned(tw))
        tc21 = reg(t20[1][0], name=f"{pre}_tc21")
        sat21 = pipe.delay(reg(sat19[0] | sat19[1], name=f"{pre}_sat20"), 1,
                           name=f"{pre}_sat21")
        # ---- 21: c for the DirectPhong operand and the cone compare; 22: those two
        # (each a carry chain behind c's), diff and q
        # Every use of a dot d (c = -dS or dR, dN) reads only hi = d >> (V - 1) and
        # whether d is 0: round(d / 2**V) = (hi + 1) >> 1, and the cone threshold
        # cos_cutoff 2**(2V - 15) is a multiple of 2**(V - 1). So c is negated at hi's width,
        # -d >> (V - 1) = ~(d >> (V - 1)) + (d's low V - 1 bits all 0), and the chains
        # span V + 8 bits, not 2V + 7.
        sp20 = sp.at(20)
        hw = 2 * V + 7 - (V - 1)
        ahi = Signal(signed(hw), name=f"{pre}_ahi20")
        m.d.comb += ahi.eq(da20 >> (V - 1))
        chi = reg(Mux(sp20, ~ahi, ahi) + (sp20 & ~da20[:V - 1].any()), name=f"{pre}_chi21",
                  shape=signed(hw))
        nza21 = reg(da20.any(), name=f"{pre}_nza21")

        def unit(hi, nonzero, name):  # clamp(round(d / 2**V), 0, 1.0) in UQ1.V; and d > 0
            pos = Signal(name=f"{pre}_{name}_pos")
            m.d.comb += pos.eq(~hi[-1] & nonzero)
            # for d > 0: round(d / 2**V) > 2**V iff hi > 2**(V + 1)
            over = hi[V + 2:].any() | (hi[V + 1] & hi[:V + 1].any())
            r = Signal(unsigned(V + 1), name=f"{pre}_{name}_r")
            m.d.comb += r.eq((hi[:V + 2] + 1) >> 1)
            return Mux(pos, Mux(over, 1 << V, r), 0), pos

        xval, _ = unit(chi, nza21, "x")
        x22 = reg(xval, name=f"{pre}_x22", shape=unsigned(V + 1))
        # the exponent: the spot light's or the material's, each chosen into a
        # register a stage earlier (both multiplexers and the choice in one clock were
        # the stage's limit)
        shininess20 = indexed_read(m, pipe, mats, "shininess", mat.at(18), f"{pre}_shininess", 20)
        n21 = reg(Mux(sp20, field(20, "spot_exponent"), shininess20), name=f"{pre}_n21")
        n22 = reg(n21, name=f"{pre}_n22")
        cone22 = reg((chi >> (V + 1 - COS.frac)) >= field(21, "spot_cos_cutoff"),
                     name=f"{pre}_cone22")
        # the N.L dot's hi and nonzero test registered first, diff at 22: the 2V + 6-bit
        # OR and the clamp in the clock after the sum were the stage's limit (9eee0de,
        # seed 1: dn20 to diff21, 6.94 ns)
        dhi21 = reg(dn20 >> (V - 1), name=f"{pre}_dhi21", shape=signed(hw))
        nzd21 = reg(dn20.any(), name=f"{pre}_nzd21")
        dval, dpos = unit(dhi21, nzd21, "d")
        diff22 = reg(dval, name=f"{pre}_diff22", shape=unsigned(V + 1))
        dpos22 = reg(dpos, name=f"{pre}_dpos22")
        qsum = Signal(unsigned(tw + 2), name=f"{pre}_qsum21")
        m.d.comb += qsum.eq(field(21, "k0") + t21 + tc21)
        qsat, _ = saturate(m, qsum, Q_FORMAT, f"{pre}_qsat21")
        q22 = reg(Mux(sat21, Q_FORMAT.max_code, qsat), name=f"{pre}_q22")
        # ---- 23-35: x^n, the specular term (phase 1) or the spot factor (phase 0)
        y35, _ = phong_stages(m, pipe, x22, n22, p.phong, prefix=f"{pre}_phong")
        assert 22 + PHONG_LATENCY == 35
        # ---- 23, 24: q normalised to the divider's 24 bits (the top bit set, q > 0)
        lz23 = reg(leading_zeros(m, q22, name=f"{pre}_qlz22"), name=f"{pre}_qlz23")
        q23 = reg(q22, name=f"{pre}_q23")
        drop = Q_FORMAT.width - p.recip.width
        qn24 = reg((q23 << lz23)[drop:Q_FORMAT.width], name=f"{pre}_qn24",
                   shape=unsigned(p.recip.width))
        lz = carry(lz23, 23, f"{pre}_qlz")
        # ---- 25-30: 1/Q = mant 2**-17 2**-shift; Q is normalised (or 0) already
        mant30, shift30, zero30 = reciprocal_stages(m, pipe, qn24, p.recip,
                                                    prefix=f"{pre}_recip", normalized=True)
        assert 24 + RECIPROCAL_LATENCY == 30
        # ---- 31-33: att = mant 2**e, e = lz + offset - shift: e >= 1 saturates (mant >=
        # 2**17); else round(mant >> -e), -e <= 24 + 5. The exponent (31), the shift
        # (32), the rounding (33): the shift and the rounding's carry chain in one clock
        # were the stage's limit, and att waits for the spot factor until 35 anyway.
        ne31 = reg(shift30 - lz.at(30) - p.att_exp_offset, name=f"{pre}_ne31",
                   shape=signed(8))
        mant31 = reg(mant30, name=f"{pre}_mant31")
        zero31 = reg(zero30, name=f"{pre}_zero31")
        dir31 = field(31, "directional")
        half32 = reg((mant31 << 1) >> ne31.as_unsigned()[:5], name=f"{pre}_att_half32",
                     shape=unsigned(len(mant31) + 1))  # mant >> -e with one more bit
        fixed32 = reg(Mux(dir31, 1 << ATT.frac, ATT.max_code), name=f"{pre}_att_fixed32",
                      shape=unsigned(ATT.width))
        use_fixed32 = reg(dir31 | zero31 | (ne31 < 0), name=f"{pre}_att_use_fixed32")
        att33 = reg(Mux(use_fixed32, fixed32, (half32 + 1) >> 1), name=f"{pre}_att33",
                    shape=unsigned(ATT.width))
        att35 = pipe.delay(att33, 2, name=f"{pre}_att")
        # ---- 36, 37: the spot factor. A spot light's phase-0 slot leaves its c^e (or 0
        # outside the cone) in spot_prev as it moves on from stage 35; its phase-1 slot
        # is right behind it (the next enabled clock) and reads it into the multiplier's
        # register. 38: the product rounded.
        sp35 = sp.at(35)
        cone35 = pipe.delay(cone22, 13, name=f"{pre}_cone")
        spot_prev = Signal(unsigned(16), name=f"{pre}_spot_prev")
        with m.If(pipe.valid[34] & sp35):
            m.d.sync += spot_prev.eq(Mux(cone35, y35, 0))
        spot35 = Mux(field(35, "spot"), spot_prev, 1 << 15)
        live37 = pipe.delay(sv.at(35) & ~sp35, 2, name=f"{pre}_live")
        f37 = pipe.mul(att35, spot35, name=f"{pre}_f37")
        f38 = reg(Mux(live37, round_shift(f37, 15), 0), name=f"{pre}_f38",
                  shape=unsigned(ATT.width))
        spec36 = reg(Mux(pipe.delay(dpos22, 13, name=f"{pre}_dpos"), y35, 0),
                     name=f"{pre}_spec36")
        spec38 = pipe.delay(spec36, 2, name=f"{pre}_spec")
        diff38 = pipe.ram_delay(diff22, 16, name=f"{pre}_diff38")
        # ---- 39-41: f diff, f spec (UQ4.14), f * light ambient (UQ.20): products, then
        # rounded
        sh = ATT.frac + COLOR.frac - ACC_FRAC
        fd41 = reg(round_shift(pipe.mul(f38, diff38, name=f"{pre}_fd40"), V),
                   name=f"{pre}_fd41", shape=unsigned(ATT.width))
        fs41 = reg(round_shift(pipe.mul(f38, spec38, name=f"{pre}_fs40"), 15),
                   name=f"{pre}_fs41", shape=unsigned(ATT.width))
        ambient38 = field(38, "ambient", elements=3)
        a41 = [reg(round_shift(pipe.mul(f38, ambient38[j], name=f"{pre}_pa{j}40"), sh),
                   name=f"{pre}_a{j}41") for j in range(3)]
        # ---- 42-44: f diff * light diffuse, f spec * light specular
        diffuse41, specular41 = field(41, "diffuse", elements=3), field(41, "specular", elements=3)
        for j in range(3):
            sums["A"][j].append(pipe.delay(a41[j], 3, name=f"{pre}_a{j}"))
            sums["D"][j].append(reg(round_shift(pipe.mul(fd41, diffuse41[j],
                                                         name=f"{pre}_pd{j}43"), sh),
                                    name=f"{pre}_d{j}44"))
            sums["S"][j].append(reg(round_shift(pipe.mul(fs41, specular41[j],
                                                         name=f"{pre}_ps{j}43"), sh),
                                    name=f"{pre}_s{j}44"))
