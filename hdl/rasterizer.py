"""Rasterizer and attribute interpolator: setup records in, one fragment per clock out."""

from amaranth.hdl import C, Cat, Module, Mux, Signal, signed, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from model.formats import PLANE_ACC_BITS, PLANE_FRAG_BITS
from model.rasterizer import PLANES, RasterizerParams

__all__ = ["RASTERIZER_LATENCY", "Rasterizer"]

#: Clocks from a record's acceptance to its first fragment on ``o`` (when the unit is
#: idle): the stepper loads the record, the row stage its first row, the emitter the span.
RASTERIZER_LATENCY = 3

#: Every group of registers with its own copy of the control state: each plane (its
#: held record fields, stepper values, row stage, emitter and skid), the edge walk
#: (``edge``) and its held record fields (``erec``), the span's position (``span``) and
#: the triangle's constants (``const``).
GROUPS = (*PLANES, "edge", "erec", "span", "const")


def _shape(fmt):
    return signed(fmt.width) if fmt.signed else unsigned(fmt.width)


class _Control:
    """One copy of the control state (every copy holds the same values; each drives
    the enables and multiplexer selects of its own group of registers only, and its
    next state is computed from its own registers, so that Yosys keeps the copies).

    Registers: ``busy`` (the stepper holds a row), ``last`` (it is the record's last
    row), ``lo`` (``~busy | last``: the stepper's next load comes from ``i``),
    ``r_valid`` (the row stage holds a row; ``r_empty``, shared, says it has no pixel),
    ``active`` (the emitter holds a fragment), ``efree`` (``~active`` or that fragment
    is its span's last), ``s_valid`` (the skid register holds a fragment that ``o`` did
    not take), and two registered products, ``take`` (``~s_valid & efree``: the emitter
    loads the row stage's span) and ``nbr`` (``~busy | ~r_valid``), so that every
    enable is one LUT of registers."""

    #: the registers of a copy (:meth:`Rasterizer.control_copies`)
    REGISTERS = ("busy", "last", "lo", "r_valid", "active", "efree", "s_valid", "take",
                 "nbr")

    def __init__(self, g: str):
        self.g = g
        self.busy = Signal(name=f"{g}_busy")
        self.last = Signal(name=f"{g}_last_row")
        self.lo = Signal(name=f"{g}_last_or_idle", init=1)
        self.r_valid = Signal(name=f"{g}_row_valid")
        self.active = Signal(name=f"{g}_active")
        self.efree = Signal(name=f"{g}_emitter_free", init=1)
        self.s_valid = Signal(name=f"{g}_skid_valid")
        self.take = Signal(name=f"{g}_take", init=1)
        self.nbr = Signal(name=f"{g}_no_row", init=1)
        #: the emitter's fragment leaves it (to ``o`` or to the skid register)
        self.e_go = Signal(name=f"{g}_e_go")
        #: the row stage loads the stepper's row
        self.r_free = Signal(name=f"{g}_row_free")
        #: the stepper's registers load (a step, or from ``i`` when ``lo``)
        self.st_en = Signal(name=f"{g}_step_en")
        #: ``i.ready``: the held record fields load
        self.i_ready = Signal(name=f"{g}_i_ready")

    def wire(self, m: Module, r_empty):
        self.r_empty = r_empty
        m.d.comb += [
            self.e_go.eq(~self.s_valid),
            self.r_free.eq(~self.r_valid | r_empty | self.take),
            self.st_en.eq(self.nbr | r_empty | self.take),  # ~busy | r_free
            self.i_ready.eq(self.st_en & self.lo),
        ]

    def update(self, m, *, load_busy, last_load, last_step, rem_zero, cnt_one, o_ready):
        g = self.g
        busy_n = Signal(name=f"{g}_busy_next")
        r_valid_n = Signal(name=f"{g}_row_valid_next")
        efree_n = Signal(name=f"{g}_emitter_free_next")
        s_valid_n = Signal(name=f"{g}_skid_valid_next")
        m.d.comb += [
            busy_n.eq(Mux(self.i_ready, load_busy, self.busy)),
            r_valid_n.eq(Mux(self.r_free, self.busy, self.r_valid)),
            efree_n.eq(Mux(self.e_go, Mux(self.efree, ~self.r_valid | self.r_empty | rem_zero,
                                          cnt_one), self.efree)),
            s_valid_n.eq((self.s_valid | self.active) & ~o_ready),
        ]
        m.d.sync += [self.busy.eq(busy_n), self.r_valid.eq(r_valid_n),
                     self.efree.eq(efree_n), self.s_valid.eq(s_valid_n),
                     self.take.eq(~s_valid_n & efree_n), self.nbr.eq(~busy_n | ~r_valid_n)]
        with m.If(self.st_en):
            with m.If(self.lo):
                m.d.sync += [self.last.eq(last_load), self.lo.eq(~load_busy | last_load)]
            with m.Else():
                m.d.sync += [self.last.eq(last_step), self.lo.eq(last_step)]
        with m.If(self.take):
            m.d.sync += self.active.eq(self.r_valid & ~self.r_empty)


class Rasterizer(wiring.Component):
    """Scan conversion and plane interpolation of triangle setup records.

    The record format, the fill rule, the DDA and the plane arithmetic are documented in
    ``model/rasterizer.py``; ``rasterizer_model`` (closed form) and
    ``RasterizerCycleModel`` (clock by clock, handshakes included) are bit-exact to this
    unit. Everything is adds, compares and muxes: no multiplier, no memory.

    Parameters
    ----------
    pixel_bits, x_bits, err_bits, acc_bits, frag_bits, matrix_bits, material_bits : int
        See :class:`model.rasterizer.RasterizerParams` (12, 15, 32, 40, 32, 16, 3).

    Members
    -------
    i : ``In(stream.Signature(StructLayout({...})))``
        One setup record (``RasterizerParams.record_formats``: 4,836 bits at the
        defaults): ``y_start`` unsigned(pixel_bits), ``rows_upper``, ``rows_lower``
        unsigned(pixel_bits + 1), ``dir`` 1 bit; for each edge ``l``, ``u``, ``b``:
        ``x``, ``k`` signed(x_bits), ``e``, ``m``, ``md`` signed(err_bits); for each
        plane of ``PLANES``: ``edge``, ``col``, ``step``, ``dy``, ``inc0``, ``inc1``
        signed(acc_bits) (wrapping); ``a00 .. a21`` signed(matrix_bits), ``material``.
        A record must be a valid DDA (``rasterizer_model`` checks: 0 <= m < D = m - md,
        -D <= e < 0, rows within 2**pixel_bits); otherwise the output is undefined.
    state : ``In(StructLayout({"x_max": unsigned(pixel_bits)}))``
        Screen width - 1; spans are clamped to [0, x_max]. Hold it constant while
        records are in flight.
    busy : ``Out(1)``
        A record is being walked, a row or a fragment is held (low: every accepted
        record's fragments have left).
    o : ``Out(stream.Signature(StructLayout({...})))``
        One fragment per covered pixel: ``x``, ``y`` unsigned(pixel_bits); per plane
        the top frag_bits of its accumulator, signed(frag_bits) (q = q_hat 2**(F-2),
        others V_norm 2**(F-2)); ``a00 .. a21``, ``material`` of its triangle.

    Structure: four registered stages, each moving when the next one is free.

    * The *stepper* holds one row of the current record: y, the rows left in the
      half, and per edge (long, and the upper or lower short edge) its x, x - x_max - 1
      (whose sign is ``x > x_max``) and the Bresenham term t = e + m (whose sign gives
      the next step's carry, so a step is one adder per register, its operand chosen
      by a register bit; the long edge also keeps the next row's term, whose sign is
      then the planes' next carry, a register bit); per plane the values on the long
      edge and on the clip column.
      The record's held fields (steps, increments, the short edges' constants and the
      lower edge's start, the triangle's constants) load with it.
    * The *row stage* holds the next span: the row's start and end clamped to
      [0, x_max] by multiplexers on the edge's sign bits, then one subtraction gives
      its length - 1 and whether it is empty (an empty row is dropped there: it is
      not valid); both start values of every plane (edge and clip column), its copy
      of whether the row starts on the clip column (the long edge off screen, one LUT
      of the stepper's sign bits), its step and the constants.
    * The *emitter* holds one span: x, the fragments left (a down-counter, and a
      register flag for "this fragment is the span's last"), y, direction, per plane
      the running value (loaded with the start value the row stage's bit chooses) and
      its step. It sends one fragment per clock and, with its
      last fragment (or when idle), takes the row stage's span.
    * A *skid register* (one fragment) catches the emitter's fragment when ``o`` is
      not ready; ``o`` shows it first, and the emitter waits while it is full.

    Every enable and multiplexer select is a register or one LUT of registers (the
    emitter's "take" and the stepper's "no row" are registered products): ``o.ready``
    only reaches the skid flags, and no carry chain feeds an enable. The control state
    is held in 22 identical copies (``_Control``, :data:`GROUPS`): one per plane (about
    500 flip-flops each), one each for the edge walk, its held record fields, the
    span's position and the triangle's constants; each copy's next state is computed
    from its own registers, so Yosys keeps them apart. What all copies share (the row
    decode of ``i``, the span's "empty", "one pixel" and "two pixels" flags, the next
    row's "last", the long edge's next carry, ``o.ready``) is broadcast to them. The
    longest carry chain between two registers is one 40-bit adder (a plane step, after
    a 2-input multiplexer), or one 33-bit DDA term (two in series, overlapping as they
    ripple, for the long edge's second row when a record loads).
    ``i.ready`` is high when the stepper is idle or leaves the record's last row, so a
    record is accepted while the emitter still works on the previous triangle.

    Throughput: one fragment per clock while spans are non-empty: no clock is lost per
    covered pixel, per row or per triangle. Overhead: one clock per row with no covered
    pixel (inside or clamped off screen), hidden when the emitter is busy with an
    earlier span; and the first fragment of a record comes ``latency`` = 3 clocks after
    it is accepted when the unit was idle. Measured by ``accuracy()``
    ("throughput_test") with the cycle model. ``i.ready`` and ``o.valid`` depend on
    registers only (not on ``o.ready``).

    Resources at the defaults: no multiplier, no ROM; per plane 11 x 40 bits of
    flip-flops (held step, dy, inc0, inc1; the stepper's edge and column values; the
    row stage's two start values and step; the emitter's value and step) and the skid's
    frag_bits; 54 40-bit adders (per plane: span, long edge, clip column; inc0/inc1 come
    precomputed). ``stage_rasterizer`` (``python -m hdl.synth --unit stage_rasterizer
    --speeds 8 --seeds 2,3``, ports on the harness's registers) at 943f4b3: 6,107 LUT4,
    1,312 CCU2C, 15,278 FF, 152.2 and 149.0 MHz at grade 8, limited by the record's row
    counts, decoded with ``i.valid`` into the 22 control copies (5.3 ns of 6.6 routing).
    """

    latency = RASTERIZER_LATENCY

    def __init__(self, *, pixel_bits=12, x_bits=15, err_bits=32, acc_bits=PLANE_ACC_BITS,
                 frag_bits=PLANE_FRAG_BITS, matrix_bits=16, material_bits=3):
        self.params = RasterizerParams(pixel_bits=pixel_bits, x_bits=x_bits,
                                       err_bits=err_bits, acc_bits=acc_bits,
                                       frag_bits=frag_bits, matrix_bits=matrix_bits,
                                       material_bits=material_bits)
        p = self.params
        self.input_layout = data.StructLayout(
            {k: _shape(f) for k, f in p.record_formats.items()})
        self.output_layout = data.StructLayout(
            {k: _shape(f) for k, f in p.fragment_formats.items()})
        self.state_layout = data.StructLayout(
            {k: _shape(f) for k, f in p.state_formats.items()})
        #: the copies of the control state (made here so that a bench can see them)
        self._ctl = {g: _Control(g) for g in GROUPS}
        super().__init__({
            "i": In(stream.Signature(self.input_layout)),
            "o": Out(stream.Signature(self.output_layout)),
            "state": In(self.state_layout),
            "busy": Out(1),
        })

    def control_copies(self) -> dict:
        """Register name -> its copies (one per group of :data:`GROUPS`): in every
        reachable state all copies of a register hold the same value."""
        return {r: [getattr(c, r) for c in self._ctl.values()] for r in _Control.REGISTERS}

    def elaborate(self, platform):
        m = Module()
        p = self.params
        A, F, X, E, PB = p.acc_bits, p.frag_bits, p.x_bits, p.err_bits, p.pixel_bits
        consts = p.constant_formats
        x_max = self.state.x_max
        ip = self.i.payload
        r_empty = Signal(name="row_empty")  # the row stage's row has no pixel
        ctl = self._ctl
        for c in ctl.values():
            c.wire(m, r_empty)
        ce, cs, cc = ctl["edge"], ctl["span"], ctl["const"]
        # -(x_max + 1), signed: x + nxm >= 0 is x > x_max
        nxm = Cat(~x_max, C(1, 1)).as_signed()

        def sig(shape, name, **kw):
            return Signal(shape, name=name, **kw)

        # ---------------------------------------------------------------- stepper
        # held record fields (loaded with the record; the edge group's)
        h = {}
        for e in ("l", "b"):
            h[f"{e}_k"] = sig(signed(X), f"rec_{e}_k")
            h[f"{e}_kp1"] = sig(signed(X), f"rec_{e}_kp1")  # k + 1 (wraps at X bits)
            h[f"{e}_m"] = sig(signed(E), f"rec_{e}_m")
            h[f"{e}_md"] = sig(signed(E), f"rec_{e}_md")
        h["b_x"] = sig(signed(X), "rec_b_x")
        h["b_g"] = sig(signed(X + 1), "rec_b_g")  # b_x - x_max - 1
        h["b_t"] = sig(signed(E + 1), "rec_b_t")  # b_e + b_m
        h["rows_lower"] = sig(unsigned(p.row_bits), "rec_rows_lower")
        h["rl_is0"] = sig(1, "rec_rows_lower_0")
        h["rl_is1"] = sig(1, "rec_rows_lower_1")
        h["rl_is2"] = sig(1, "rec_rows_lower_2")
        h["dir"] = sig(1, "rec_dir")
        hp = {pl: {f: sig(signed(A), f"rec_{pl}_{f}") for f in ("step", "dy", "inc0", "inc1")}
              for pl in PLANES}
        hc = {c: sig(_shape(f), f"rec_{c}") for c, f in consts.items()}

        y = sig(unsigned(PB), "row_y")
        left = sig(unsigned(p.row_bits), "rows_left")  # in this half, incl. this row
        lower = sig(1, "lower")
        sw = sig(1, "switch")  # the next step enters the lower half (left == 1, upper)
        pre_last = sig(1, "pre_last")  # the next row is the record's last
        xl, xs = sig(signed(X), "x_long"), sig(signed(X), "x_short")
        gl, gs = sig(signed(X + 1), "g_long"), sig(signed(X + 1), "g_short")  # x - x_max - 1
        tl, ts = sig(signed(E + 1), "t_long"), sig(signed(E + 1), "t_short")  # e + m
        sk, skp1 = sig(signed(X), "short_k"), sig(signed(X), "short_kp1")
        sm, smd = sig(signed(E), "short_m"), sig(signed(E), "short_md")
        acc_e = {pl: sig(signed(A), f"{pl}_on_edge") for pl in PLANES}
        acc_c = {pl: sig(signed(A), f"{pl}_on_col") for pl in PLANES}
        carry = {pl: sig(1, f"{pl}_carry") for pl in PLANES}  # copies of ~tl[E]
        # the long edge's term a row ahead, t of the next row, so that the planes' next
        # carry is its sign, a register bit: out of the step's adder into the 18 planes'
        # copies it was the stage's limit (8931743, seed 2: 6.82 ns, 4.60 of it routing)
        tl2 = sig(signed(E + 1), "t_long_ahead")

        # the record's first row, from i
        has_upper = ip.rows_upper != 0
        rl_in = ip.rows_lower
        load_busy = self.i.valid & (has_upper | (rl_in != 0))
        last_load = Mux(has_upper, (ip.rows_upper == 1) & (rl_in == 0), rl_in == 1)
        pre_last_load = Mux(has_upper, Mux(ip.rows_upper == 1, rl_in == 1,
                                           (ip.rows_upper == 2) & (rl_in == 0)), rl_in == 2)
        tl_in = sig(signed(E + 1), "t_long_in")
        gl_in = sig(signed(X + 1), "g_long_in")
        tu_in, tb_in = sig(signed(E + 1), "t_upper_in"), sig(signed(E + 1), "t_lower_in")
        gu_in, gb_in = sig(signed(X + 1), "g_upper_in"), sig(signed(X + 1), "g_lower_in")
        m.d.comb += [tl_in.eq(ip.l_e + ip.l_m), gl_in.eq(ip.l_x + nxm),
                     tu_in.eq(ip.u_e + ip.u_m), tb_in.eq(ip.b_e + ip.b_m),
                     gu_in.eq(ip.u_x + nxm), gb_in.eq(ip.b_x + nxm)]
        carry_in = ~tl_in[E]
        # the second row's term, t + m or t + md as t's sign says: both sums in parallel,
        # each one carry chain behind tl_in's (whose low bits they take as they ripple)
        tl2_m, tl2_md = sig(signed(E + 1), "t_long_in_m"), sig(signed(E + 1), "t_long_in_md")
        m.d.comb += [tl2_m.eq(tl_in + ip.l_m), tl2_md.eq(tl_in + ip.l_md)]
        tl2_in = Mux(carry_in, tl2_md, tl2_m)

        def kp1(k):
            return (k + 1)[:X].as_signed()

        # one row down: each edge's registers step by k or k + 1 (the carry, a sign bit)
        # (x steps by this row's carry, c = ~t[E]; the term given, t, by its own sign:
        # the long edge's is a row ahead)
        def dda(x, g, c, t, k, k1, em, emd, name):
            kk = Mux(c, k1, k)
            v = sig(signed(X + 1), f"{name}_v")
            w = sig(signed(X + 1), f"{name}_w")
            t_n = sig(signed(E + 1), f"{name}_t_next")
            m.d.comb += [v.eq(x + kk), w.eq(g + kk), t_n.eq(t + Mux(~t[E], emd, em))]
            # g follows x's wrap at X bits: flip its top bit when x + k overflows
            g_n = Cat(w[:X], w[X] ^ v[X] ^ v[X - 1]).as_signed()
            return v[:X].as_signed(), g_n, t_n

        xl_n, gl_n, tl2_n = dda(xl, gl, ~tl[E], tl2, h["l_k"], h["l_kp1"], h["l_m"],
                                h["l_md"], "long")
        xs_n, gs_n, ts_n = dda(xs, gs, ~ts[E], ts, sk, skp1, sm, smd, "short")
        left_is2 = left == 2

        with m.If(ctl["erec"].i_ready):
            m.d.sync += [
                h["l_k"].eq(ip.l_k), h["l_kp1"].eq(kp1(ip.l_k)), h["l_m"].eq(ip.l_m),
                h["l_md"].eq(ip.l_md), h["b_k"].eq(ip.b_k), h["b_kp1"].eq(kp1(ip.b_k)),
                h["b_m"].eq(ip.b_m), h["b_md"].eq(ip.b_md), h["b_x"].eq(ip.b_x),
                h["b_g"].eq(gb_in), h["b_t"].eq(tb_in), h["rows_lower"].eq(rl_in),
                h["rl_is0"].eq(rl_in == 0), h["rl_is1"].eq(rl_in == 1),
                h["rl_is2"].eq(rl_in == 2), h["dir"].eq(ip.dir),
            ]
        for pl in PLANES:
            with m.If(ctl[pl].i_ready):
                m.d.sync += [hp[pl][f].eq(ip[f"{pl}_{f}"]) for f in hp[pl]]
        with m.If(cc.i_ready):
            m.d.sync += [hc[c].eq(ip[c]) for c in consts]

        with m.If(ce.st_en):
            with m.If(ce.lo):  # from i (garbage when nothing is accepted: busy is low)
                m.d.sync += [
                    y.eq(ip.y_start), lower.eq(~has_upper),
                    left.eq(Mux(has_upper, ip.rows_upper, rl_in)),
                    sw.eq(has_upper & (ip.rows_upper == 1)), pre_last.eq(pre_last_load),
                    xl.eq(ip.l_x), gl.eq(gl_in), tl.eq(tl_in), tl2.eq(tl2_in),
                    xs.eq(Mux(has_upper, ip.u_x, ip.b_x)), gs.eq(Mux(has_upper, gu_in, gb_in)),
                    ts.eq(Mux(has_upper, tu_in, tb_in)),
                    sk.eq(Mux(has_upper, ip.u_k, ip.b_k)),
                    skp1.eq(Mux(has_upper, kp1(ip.u_k), kp1(ip.b_k))),
                    sm.eq(Mux(has_upper, ip.u_m, ip.b_m)),
                    smd.eq(Mux(has_upper, ip.u_md, ip.b_md)),
                ]
            with m.Else():  # one row down (this is not the record's last row)
                m.d.sync += [y.eq(y + 1), xl.eq(xl_n), gl.eq(gl_n), tl.eq(tl2),
                             tl2.eq(tl2_n)]
                with m.If(sw):  # into the lower half: its edge starts
                    m.d.sync += [lower.eq(1), sw.eq(0), left.eq(h["rows_lower"]),
                                 pre_last.eq(h["rl_is2"]),
                                 xs.eq(h["b_x"]), gs.eq(h["b_g"]), ts.eq(h["b_t"]),
                                 sk.eq(h["b_k"]), skp1.eq(h["b_kp1"]), sm.eq(h["b_m"]),
                                 smd.eq(h["b_md"])]
                with m.Else():
                    m.d.sync += [left.eq(left - 1), sw.eq(left_is2 & ~lower),
                                 pre_last.eq(Mux(left_is2 & ~lower, h["rl_is1"],
                                                 (left == 3) & (lower | h["rl_is0"]))),
                                 xs.eq(xs_n), gs.eq(gs_n), ts.eq(ts_n)]
        for pl in PLANES:
            c = ctl[pl]
            with m.If(c.st_en):
                with m.If(c.lo):
                    m.d.sync += [acc_e[pl].eq(ip[f"{pl}_edge"]), acc_c[pl].eq(ip[f"{pl}_col"]),
                                 carry[pl].eq(carry_in)]
                with m.Else():
                    inc = Mux(carry[pl], hp[pl]["inc1"], hp[pl]["inc0"])
                    m.d.sync += [acc_e[pl].eq(acc_e[pl] + inc),  # wraps at A bits
                                 acc_c[pl].eq(acc_c[pl] + hp[pl]["dy"]),
                                 carry[pl].eq(~tl2[E])]

        # -------------------------------------------------------------- row stage
        # the stepper's row clamped to [0, x_max]: a, b are (start, end) for dir 1 and
        # (end, start) for dir 0, so the span has a - b + 1 pixels (none if negative)
        d = h["dir"]
        a, b = sig(signed(X), "clamp_a"), sig(signed(X), "clamp_b")
        diff = sig(signed(X + 1), "span_diff")
        m.d.comb += [
            a.eq(Mux(d, Mux(gl[X], xl, x_max), Mux(gs[X], xs, x_max))),
            b.eq(Mux(d, Mux(xs[X - 1], 0, xs), Mux(xl[X - 1], 0, xl))),
            diff.eq(a - b),
        ]
        r_x, r_rem = sig(unsigned(PB), "row_x"), sig(unsigned(PB), "row_rem")
        r_y, r_dir = sig(unsigned(PB), "row_span_y"), sig(1, "row_dir")
        r_zero, r_one = sig(1, "row_rem_0"), sig(1, "row_rem_1")  # a span of 1, 2 pixels
        # both of a plane's start values, and whether the row starts on the clip column
        # (the long edge off screen), each plane its own copy of that bit: it comes from
        # the stepper's registers through one LUT (the emitter chooses; were the stepper
        # to keep it, it would come out of the long edge's adder to the 18 planes)
        r_acc_e = {pl: sig(signed(A), f"{pl}_row_on_edge") for pl in PLANES}
        r_acc_c = {pl: sig(signed(A), f"{pl}_row_on_col") for pl in PLANES}
        r_use_col = {pl: sig(1, f"{pl}_row_use_col") for pl in PLANES}
        use_col = Mux(d, ~gl[X], xl[X - 1])
        r_step = {pl: sig(signed(A), f"{pl}_row_step") for pl in PLANES}
        r_const = {c: sig(_shape(f), f"row_{c}") for c, f in consts.items()}
        with m.If(cs.r_free):
            m.d.sync += [r_x.eq(Mux(d, a, b)[:PB]), r_rem.eq(diff[:PB]), r_y.eq(y),
                         r_empty.eq(diff[X]), r_zero.eq(diff[:PB] == 0),
                         r_one.eq(diff[:PB] == 1), r_dir.eq(d)]
        with m.If(cc.r_free):
            m.d.sync += [r_const[c].eq(hc[c]) for c in consts]
        for pl in PLANES:
            with m.If(ctl[pl].r_free):
                m.d.sync += [r_acc_e[pl].eq(acc_e[pl]), r_acc_c[pl].eq(acc_c[pl]),
                             r_use_col[pl].eq(use_col), r_step[pl].eq(hp[pl]["step"])]

        # ---------------------------------------------------------------- emitter
        ex, ey = sig(unsigned(PB), "span_x"), sig(unsigned(PB), "span_y")
        ecnt, edir = sig(unsigned(PB), "span_left"), sig(1, "span_dir")
        ecnt_one = sig(1, "span_left_1")
        eacc = {pl: sig(signed(A), f"{pl}_span") for pl in PLANES}
        estep = {pl: sig(signed(A), f"{pl}_step") for pl in PLANES}
        econst = {c: sig(_shape(f), f"span_{c}") for c, f in consts.items()}
        with m.If(cs.e_go):
            with m.If(cs.efree):
                m.d.sync += [ex.eq(r_x), ey.eq(r_y), ecnt.eq(r_rem), edir.eq(r_dir),
                             ecnt_one.eq(r_one)]
            with m.Else():
                m.d.sync += [ex.eq((ex + Mux(edir, -1, 1))[:PB]), ecnt.eq(ecnt - 1),
                             ecnt_one.eq(ecnt == 2)]
        with m.If(cc.take):
            m.d.sync += [econst[c].eq(r_const[c]) for c in consts]
        for pl in PLANES:
            c = ctl[pl]
            with m.If(c.e_go):  # wraps at A bits
                start = Mux(r_use_col[pl], r_acc_c[pl], r_acc_e[pl])
                m.d.sync += eacc[pl].eq(Mux(c.efree, start, eacc[pl] + estep[pl]))
            with m.If(c.take):
                m.d.sync += estep[pl].eq(r_step[pl])

        # ----------------------------------------------------------- skid and o
        op = self.o.payload
        sx, sy = sig(unsigned(PB), "skid_x"), sig(unsigned(PB), "skid_y")
        sacc = {pl: sig(signed(F), f"{pl}_skid") for pl in PLANES}
        sconst = {c: sig(_shape(f), f"skid_{c}") for c, f in consts.items()}
        with m.If(cs.e_go):
            m.d.sync += [sx.eq(ex), sy.eq(ey)]
        with m.If(cc.e_go):
            m.d.sync += [sconst[c].eq(econst[c]) for c in consts]
        m.d.comb += [op.x.eq(Mux(cs.s_valid, sx, ex)), op.y.eq(Mux(cs.s_valid, sy, ey)),
                     *(op[c].eq(Mux(cc.s_valid, sconst[c], econst[c])) for c in consts)]
        for pl in PLANES:
            c = ctl[pl]
            with m.If(c.e_go):
                m.d.sync += sacc[pl].eq(eacc[pl][A - F:])
            m.d.comb += op[pl].eq(Mux(c.s_valid, sacc[pl], eacc[pl][A - F:]))

        # ---------------------------------------------------------------- control
        for c in ctl.values():
            c.update(m, load_busy=load_busy, last_load=last_load, last_step=pre_last,
                     rem_zero=r_zero, cnt_one=ecnt_one, o_ready=self.o.ready)
        m.d.comb += [
            self.i.ready.eq(ce.i_ready),
            self.o.valid.eq(cs.s_valid | cs.active),
            self.busy.eq(ce.busy | (cs.r_valid & ~r_empty) | cs.active | cs.s_valid),
        ]
        return m
