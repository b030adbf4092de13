"""Bounded model checks of the pixel-pipeline stages and of the whole pipeline.

The harness is ``tb/formal.py`` (``check_bmc``, :class:`~tb.formal.Bench`, the stream
rules). A stage's state ports (``state``, ``materials``, ``lights``, ``mode`` ...) are
free in the first clock after reset and then held (the documented "hold it constant
while fragments are in flight"); its memory read ports' ``data`` is free at every clock
(any map contents, even changing ones) unless a property models the memory. What is
checked (``STAGE_CHECKS``; the long ones only in ``make formal``):

fixed-latency stages (Perspective, BumpEngine, TextureSampler, CubeSampler, Normalizer,
Blend, DepthFramebuffer): the stream rules of the units (``<stage>.stall_rule``: ready
rule and stall rule, 2-induction, i.e. at every clock; ``<stage>.stream``: ready rule,
occupancy and fixed latency: one result per input, in order, none without one), and:

* perspective (long): x, y, the bump matrix and the material leave with their own
  fragment; a linear plane is exactly round_shift(plane) saturated, the flag set iff one
  saturates; q <= 0 zeroes every homogeneous plane and sets the flag.
* bump: a material without a bump map, or A = 0, gives N' = N unflagged; a flagged N'
  has a component at the format's limit; (long) an all-zero map gives N' = N.
* texture / cube sampler (the cube sampler's long): a material without a map gives
  white / black (and the zero direction black); with every bank holding one word (any
  four), the nearest filter returns one of them, all three channels, and four equal
  words filter to that word whatever the bilinear weights (they sum to one; the one
  rounding is exact).
* normaliser (long): zero iff v = 0 (then u = 0); clamped iff a component is the
  most negative code; u_i has the sign of v_i, 0 for v_i = 0; (narrow widths)
  |u_i| <= 1.0 and the largest |u_i| >= 1/sqrt(3) - 1 ulp.
* blend (long; a material without reflectivity): T = 0 and spec = 0 give black;
  spec >= 1.0 gives 255 (saturation, no wrap).
* depth/frame buffer: against a model of the depth buffer at one symbolic address
  (any pixel, any initial depth, the read port transparent for the write as the
  simulation top builds it): ``passed`` is GL_LESS against the depth the fragments
  before it left (back-to-back fragments on one pixel included), the stored word
  changes by exactly the passing fragments' writes, and both writes carry the
  fragment of stage 1.

variable-rate stages, with rules of their own:

* rasterizer (one record, many fragments): stall rule (2-induction, with its copies
  of the control state agreeing); no fragment without a record with rows taken since
  the unit was last idle; ``busy`` low means no fragment and ``i.ready``; (long) x
  within [0, x_max] for every record (at narrow and at the default widths).
* lighting (one pixel per K clocks, a pipeline that never stalls, results in an output
  FIFO): the credit rule's invariant (1-induction: the count of pixels taken and not
  yet out is the pixels in the pipeline with a result to write plus the FIFO's words,
  and the FIFO never refuses a write); (long) stall rule (2-induction, with it); a
  reference of the documented schedule from the state ports alone (K = max(1, max
  over channels of the enabled lights plus the spot lights) in directphong mode, 1 in
  reflectance mode, and no pixel while OUTPUT_CREDITS are in the stage): ``i.ready``
  equals the reference's at every clock, and (long) so does the last stage's valid
  bit: every pixel's last round leaves the pipeline exactly once, in order, L + K - 1
  clocks after it was taken.
* fragment stages (``hdl/fragment.py``, both kinds VisaPlusCore builds): with a
  sequence number in ``x``, side data leaves with its own fragment, once, in order:
  the reflect stage's delay line (with the stream rules; the stall rule long) and
  (long) a FIFO-mode stage (the arctan unit, an 8-deep FIFO: also its stall rule and
  that the FIFO never holds the input back); (long) the lighting stage's 64-deep side
  FIFO never holds its input back.

the whole pipeline (``VisaPlusCore``, default widths: setup records in, depth-tested
fragments out, every map, depth and frame-buffer port free):

* ``visaplus.valid_held`` (default suite): valid held while stalled on every stream
  inside it (rasterizer, perspective, each of the 9 FragmentStages) and on its output,
  by 2-induction: at every clock, unbounded, so also where BMC cannot go (the first
  stall inside the pipeline is some 96 clocks in: every ready inside comes from the
  output's or from the lighting stage's K rounds; the first output some 145). It has
  no cover for that reason; ``tests/test_formal.py`` seeds a bug in the blend stage
  (valid dropped after a stalled clock) that it must report. The payload half is each
  stage's own ``stall_rule`` (with it, the whole datapath is in the induction: no
  answer in 10 minutes).
* ``visaplus.flow`` (long) to 6 clocks, ``visaplus.deep`` (long) to 40 with one-row
  records (:class:`OneRowRecords`): fragments flowing through the first five stages:
  the same valid-held rules (there vacuous: no stall that early), fragments in flight
  (out of the rasterizer, not yet out of the pipeline) never negative and none out
  without one in flight; none out of the rasterizer without a record since it was
  last idle; ``busy`` low means nothing in flight. Deeper is out of z3's reach here
  (50 clocks took 18 minutes, the 51st no answer in 10 more), so "one output per
  input" is checked per stage only, not end to end.
"""

from __future__ import annotations

import importlib
import math

from amaranth.hdl import Cat, Const, Module, Mux, Shape, Signal, Value, signed, unsigned
from amaranth.lib import data, wiring

from hdl.arctan import ARCTAN_LATENCY
from model.lighting import OUTPUT_CREDITS
from model.lighting import STATE_SETTLE as _LIGHTING_SETTLE
from tb.formal import (
    CONTROL_ARGS,
    Bench,
    Check,
    Property,
    _abs,
    _on_output,
    fixed_latency,
    occupancy,
    ready_rule,
    stall_rule,
)

__all__ = [
    "STAGES",
    "STAGE_CHECKS",
    "Exposed",
    "OneRowRecords",
    "Pinned",
    "depth_test_with",
    "stage",
    "stall_rule_at",
]


# ------------------------------------------------------------------ designs

#: stage name -> (module, class) of its component
STAGES = {
    "rasterizer": ("hdl.rasterizer", "Rasterizer"),
    "perspective": ("hdl.perspective", "Perspective"),
    "bump": ("hdl.bump", "BumpEngine"),
    "texture_sampler": ("hdl.texture_sampler", "TextureSampler"),
    "cube_sampler": ("hdl.cube_sampler", "CubeSampler"),
    "normalize": ("hdl.normalize", "Normalizer"),
    "lighting": ("hdl.lighting", "Lighting"),
    "blend": ("hdl.blend", "Blend"),
    "depth_framebuffer": ("hdl.depth_framebuffer", "DepthFramebuffer"),
}


def stage(name: str, **params):
    """A fresh component of pipeline stage ``name`` (defaults otherwise)."""
    module, cls = STAGES[name]
    return getattr(importlib.import_module(module), cls)(**params)


def _stage_latency(name: str) -> int:
    module, cls = STAGES[name]
    return getattr(importlib.import_module(module), cls).latency


class Exposed(wiring.Component):
    """``inner`` with the ports of ``unit`` (a component inside it) other than its
    streams made ports of its own: a FragmentStage leaves the unit's state and memory
    ports to the caller, and a bench can only make its own ports free."""

    def __init__(self, inner, unit):
        self.inner, self.unit = inner, unit
        self.latency = inner.latency
        self.extra = [k for k in unit.signature.members if k not in ("i", "o")]
        members = dict(inner.signature.members)
        members.update({k: unit.signature.members[k] for k in self.extra})
        super().__init__(members)

    def elaborate(self, platform):
        m = Module()
        m.submodules.inner = self.inner
        wiring.connect(m, wiring.flipped(self.i), self.inner.i)
        wiring.connect(m, self.inner.o, wiring.flipped(self.o))
        mine = {path: value for path, _, value in self.signature.flatten(self)}
        for path, member, value in self.unit.signature.flatten(self.unit):
            if path[0] in self.extra:
                if member.flow == wiring.In:
                    m.d.comb += value.eq(mine[path])
                else:
                    m.d.comb += mine[path].eq(value)
        return m


class Pinned(wiring.Component):
    """``inner`` with some of its ports tied to constants (``pins``: member name ->
    integer code): Yosys then removes the logic those values switch off, which a
    property about one mode does not need (an assumption would leave it to the
    solver). ``params``, ``latency`` and the other members are ``inner``'s; a pinned
    member reads as a constant view of its layout."""

    def __init__(self, inner, **pins):
        self.inner, self.pins = inner, pins
        self.params, self.latency = inner.params, inner.latency
        members = inner.signature.members
        super().__init__({k: v for k, v in members.items() if k not in pins})
        for k, code in pins.items():
            shape = members[k].shape
            const = Const(code, Shape.cast(shape).width)
            setattr(self, k, data.View(shape, const) if isinstance(shape, data.Layout)
                    else const)

    def elaborate(self, platform):
        m = Module()
        m.submodules.inner = inner = self.inner
        for k, code in self.pins.items():
            m.d.comb += getattr(inner, k).eq(code)
        mine = {path: value for path, _, value in self.signature.flatten(self)}
        for path, member, value in inner.signature.flatten(inner):
            if path[0] not in self.pins:
                if member.flow == wiring.In:
                    m.d.comb += value.eq(mine[path])
                else:
                    m.d.comb += mine[path].eq(value)
        return m


def _core(**params):
    from hdl.visaplus import VisaPlusCore
    from model.render import PipelineParams
    return VisaPlusCore(PipelineParams(**params))


class OneRowRecords(wiring.Component):
    """``core`` (a VisaPlusCore) fed records of one row spanning the whole screen:
    ``rows_upper`` = 1, ``rows_lower`` = 0, ``dir`` = 0, long edge at x = 0, short edge
    past the right border, so each record is x_max + 1 fragments, one per clock; the
    other record fields stay free. The deep check of the whole pipeline uses it: the
    rasterizer's walk of any record is checked on its own, and a fixed walk leaves the
    solver the pipeline's control (the stages' valid bits, the lighting schedule, the
    side FIFO), not the edge arithmetic, at every clock."""

    def __init__(self, core):
        self.core = core
        super().__init__(dict(core.signature.members))

    def elaborate(self, platform):
        m = Module()
        m.submodules.core = core = self.core
        mine = {path: value for path, _, value in self.signature.flatten(self)}
        for path, member, value in core.signature.flatten(core):
            if member.flow == wiring.In:
                m.d.comb += value.eq(mine[path])
            else:
                m.d.comb += mine[path].eq(value)
        rec = core.i.payload
        for k, v in (("rows_upper", 1), ("rows_lower", 0), ("dir", 0), ("l_x", 0)):
            m.d.comb += rec[k].eq(v)
        m.d.comb += rec.u_x.eq((1 << (len(rec.u_x) - 1)) - 1)
        return m

    def __getattr__(self, name):  # the core's stages, for properties that look inside
        if name in ("rasterizer", "perspective", "stages"):
            return getattr(self.core, name)
        raise AttributeError(name)


def _core_one_row(**params):
    return OneRowRecords(_core(**params))


def _fifo_stage(**params):
    """A FragmentStage in FIFO mode (the lighting stage's kind) around the arctan unit
    (latency ARCTAN_LATENCY) with an 8-deep side FIFO and ``x`` as side data: the same FIFO logic
    at a size the solver can follow through its first results."""
    from amaranth.hdl import unsigned

    from hdl.fragment import FragmentStage, layout_fields
    from tb.units import component
    unit = component("arctan", **params)
    frag = {**layout_fields(unit.input_layout), "x": unsigned(12)}
    return Exposed(FragmentStage(unit, frag, fifo_depth=8), unit)


def _fragment_stage(name: str, **params):
    """The FragmentStage ``name`` exactly as VisaPlusCore builds it, its unit's other
    ports exposed."""
    core = _core(**params)
    # the rest of the core is built but never elaborated: tell Amaranth so (its
    # UnusedElaboratable warning), the way an elaborated object is marked
    for obj in (core, core.rasterizer, core.perspective, *core.units.values(),
                *core.stages.values(), *(s.sideband for s in core.stages.values()),
                *core.skids.values(), core.span, core.span.fifo):
        if obj is not None:
            obj._MustUse__used = True
    st = core.stages[name]
    return Exposed(st, st.unit)


# ------------------------------------------------------- stream rules anywhere

def stall_rule_at(get, label: str, *, cover: bool = True, payload: bool = True) -> Property:
    """The stall rule of the stream ``get(bench)`` (any stream in the design); without
    ``payload`` only its valid half (no datapath in the model)."""
    def prop(b: Bench) -> None:
        s = get(b)
        stalled = b.past(s.valid & ~s.ready, name=f"stalled_{label}")
        with b.m.If(stalled):
            b.check(s.valid, f"stall_rule[{label}]: valid held while stalled")
            if payload:
                held = b.past(s.payload, name=f"payload_{label}")
                b.check(Value.cast(s.payload) == Value.cast(held),
                        f"stall_rule[{label}]: payload held while stalled")
        if cover:
            b.cover(stalled & s.ready, f"stall_rule[{label}]: a stall ends")
    prop.__name__ = f"stall_rule[{label}]"
    return prop


def _accepted(s):
    return s.valid & s.ready


def _count(b: Bench, inc, dec, bits: int, name: str) -> Signal:
    """inc - dec summed over the clocks since reset (signed, ``bits`` wide)."""
    n = Signal(signed(bits), name=name)
    b.m.d.sync += n.eq(n + inc - dec)
    return n


# ----------------------------------------------------------------- perspective

def perspective_pass_through(b: Bench) -> None:
    """x, y, a00 .. a21 and the material leave with their own fragment."""
    from hdl.perspective import PASS_FIELDS
    o, v = b.dut.o.payload, b.shadow()
    with _on_output(b, "perspective_pass_through"):
        for k in PASS_FIELDS:
            b.check(o[k] == v[k], f"perspective: {k} passes through")


def _hom(b: Bench, plane: str):
    from model.rasterizer import PLANE_ATTRIBUTE
    return b.dut.state[PLANE_ATTRIBUTE[plane]]


def perspective_linear(b: Bench) -> None:
    """A linear plane is round_shift(plane, F - 2 - (w - s)) (ties away from zero)
    saturated to its format; with every plane linear the flag is set iff one
    saturates."""
    from model.perspective import ATTR_PLANES
    from model.rasterizer import PLANE_FORMAT
    p, o, v = b.dut.params, b.dut.o.payload, b.shadow()
    overs = []
    with _on_output(b, "perspective_linear"):
        for pl in ATTR_PLANES:
            fmt, k = PLANE_FORMAT[pl], p.linear_shift(pl)
            x = v[pl]
            mag = Signal(len(x) + 1, name=f"lin_{pl}_mag")
            b.m.d.comb += mag.eq((_abs(x) + (1 << (k - 1))) >> k)  # |x| rounded half up
            r = Signal(signed(len(x) + 2), name=f"lin_{pl}_ref")
            b.m.d.comb += r.eq(Mux(x < 0, -mag, mag))
            over = (r > fmt.max_code) | (r < fmt.min_code)
            overs.append(over)
            ref = Mux(r > fmt.max_code, fmt.max_code, Mux(r < fmt.min_code, fmt.min_code, r))
            with b.m.If(~_hom(b, pl)):
                b.check(o[pl] == ref, f"perspective: linear {pl} = round_shift, saturated")
        any_hom = Cat(*(_hom(b, pl) for pl in ATTR_PLANES)).any()
        with b.m.If(~any_hom):
            b.check(o.persp_clamped == Cat(*overs).any(),
                    "perspective: all linear: flag iff a plane saturates")


def perspective_no_reciprocal(b: Bench) -> None:
    """q <= 0 (no reciprocal): every homogeneous plane is 0 and the flag is set."""
    from model.perspective import ATTR_PLANES
    o, v = b.dut.o.payload, b.shadow()
    b.cover(b.dut.o.valid & (v.q <= 0), "perspective_no_reciprocal: an output with q <= 0")
    with b.m.If(b.dut.o.valid & (v.q <= 0)):
        for pl in ATTR_PLANES:
            with b.m.If(_hom(b, pl)):
                b.check((o[pl] == 0) & o.persp_clamped,
                        f"perspective: q <= 0 gives homogeneous {pl} = 0, flagged")


# ------------------------------------------------------------------------- bump

def bump_invariants(b: Bench) -> None:
    """No bump map, or A = 0: N' = N, not flagged; flagged: a component of N' is at
    the format's limit."""
    from model.bump import MATRIX_FIELDS, NORMAL_FIELDS
    p, o, v = b.dut.params, b.dut.o.payload, b.shadow()
    fmt = p.vector_format
    enable = b.dut.state[v.material].enable
    a_zero = Cat(*(v[k] for k in MATRIX_FIELDS)) == 0
    same = Cat(*(o[k] == v[k] for k in NORMAL_FIELDS)).all()
    with _on_output(b, "bump_invariants"):
        with b.m.If(~enable | a_zero):
            b.check(same & ~o.bump_clamped, "bump: no map or A = 0 gives N' = N, unflagged")
        with b.m.If(o.bump_clamped):
            b.check(Cat(*[(o[k] == fmt.max_code) | (o[k] == fmt.min_code)
                          for k in NORMAL_FIELDS]).any(),
                    "bump: flagged N' has a component at the format's limit")
    b.cover(o.bump_clamped & b.dut.o.valid, "bump: a flagged output")


def _banks_hold(b: Bench, value=None) -> list:
    """Assume every bank's read data is one word for the whole trace (``value``: that
    word for every bank, else any word per bank); returns the four words."""
    banks = b.dut.banks
    words = []
    for k in range(4):
        data = banks[k].data
        if value is not None:
            b.assume(data == value, f"bank{k}_data_fixed")
        else:
            held = b.past(data, name=f"bank{k}_data")
            with b.m.If(~b.first):
                b.assume(data == held, f"bank{k}_data_constant")
        words.append(data)
    return words


def bump_zero_map(b: Bench) -> None:
    """An all-zero bump map gives N' = N, unflagged, in either filter mode."""
    from model.bump import NORMAL_FIELDS
    _banks_hold(b, 0)
    o, v = b.dut.o.payload, b.shadow()
    with _on_output(b, "bump_zero_map"):
        b.check(Cat(*(o[k] == v[k] for k in NORMAL_FIELDS)).all() & ~o.bump_clamped,
                "bump: zero map gives N' = N")


# ------------------------------------------------------------- map samplers

def _channels(word):
    return [word[8 * c:8 * c + 8] for c in range(3)]


def _filter(b: Bench, fields, show, bilinear, label: str) -> None:
    """Every bank holds one word for the whole trace (any four words): the nearest
    filter returns the three channels of one of them; when the four are equal, the
    bilinear filter returns that word too (its weights sum to one, the rounding is
    exact) whatever the weights."""
    words = _banks_hold(b)
    o = b.dut.o.payload
    out = Cat(*(o[f] for f in fields))
    same = Cat(*(w == words[0] for w in words[1:])).all()
    with _on_output(b, f"{label}_filter"):
        with b.m.If(show & ~bilinear):
            b.check(Cat(*(out == w for w in words)).any(), f"{label}: nearest returns a texel")
        with b.m.If(show & bilinear & same):
            b.check(out == words[0], f"{label}: bilinear of four equal texels is the texel")
    b.cover(b.dut.o.valid & show & bilinear & same, f"{label}: a bilinear output")
    b.cover(b.dut.o.valid & show & ~bilinear, f"{label}: a nearest output")


def texture_invariants(b: Bench) -> None:
    """No texture: (255, 255, 255)."""
    o, v = b.dut.o.payload, b.shadow()
    with _on_output(b, "texture_invariants"):
        with b.m.If(~b.dut.state[v.material].enable):
            b.check((o.tr == 255) & (o.tg == 255) & (o.tb == 255),
                    "texture: no texture gives white")


def texture_filter(b: Bench) -> None:
    v = b.shadow()
    mat = b.dut.state[v.material]
    _filter(b, ("tr", "tg", "tb"), mat.enable, mat.bilinear, "texture")


def cube_invariants(b: Bench) -> None:
    """No map for the material, or the zero direction: black."""
    p, o, v = b.dut.params, b.dut.o.payload, b.shadow()
    zero = Cat(*(v[f] for f in p.input_fields)) == 0
    with _on_output(b, "cube_invariants"):
        with b.m.If(~b.dut.state[v.material].enable | zero):
            b.check(Cat(*(o[f] for f in p.output_fields)) == 0,
                    "cube: no map or zero direction gives black")


def cube_filter(b: Bench) -> None:
    p, v = b.dut.params, b.shadow()
    mat = b.dut.state[v.material]
    zero = Cat(*(v[f] for f in p.input_fields)) == 0
    _filter(b, p.output_fields, mat.enable & ~zero, mat.bilinear, "cube")


# ------------------------------------------------------------------- normaliser

def normalize_flags(b: Bench) -> None:
    """zero iff v = 0, and then u = 0; clamped iff a component is the most negative
    code; u_i has the sign of v_i or is 0, and is 0 for v_i = 0."""
    p, o, v = b.dut.params, b.dut.o.payload, b.shadow()
    comps = [v.x, v.y, v.z]
    us = [o.ux, o.uy, o.uz]
    with _on_output(b, "normalize_flags"):
        b.check(o.zero == (Cat(*comps) == 0), "normalize: zero iff v == 0")
        with b.m.If(o.zero):
            b.check(Cat(*us) == 0, "normalize: zero gives u = 0")
        b.check(o.clamped == Cat(*(c == p.input_format.min_code for c in comps)).any(),
                "normalize: clamped iff a component is the most negative code")
        for a, c, u in zip("xyz", comps, us, strict=True):
            b.check((u == 0) | ((u < 0) == (c < 0)), f"normalize: u{a} has the sign of v{a}")
            with b.m.If(c == 0):
                b.check(u == 0, f"normalize: v{a} = 0 gives u{a} = 0")


def normalize_magnitude(b: Bench) -> None:
    """|u_i| <= 1.0, and the largest |u_i| is at least 1/sqrt(3) - 1 ulp (each u_i is
    within one ulp of v_i/|v|, as documented: the rsqrt table and the products)."""
    p, o, v = b.dut.params, b.dut.o.payload, b.shadow()
    one = 1 << p.out_frac
    us = [o.ux, o.uy, o.uz]
    floor_max = math.floor(one / math.sqrt(3) - 1) + 1
    with _on_output(b, "normalize_magnitude"):
        for a, u in zip("xyz", us, strict=True):
            b.check(_abs(u) <= one, f"normalize: |u{a}| <= 1.0")
        with b.m.If(Cat(v.x, v.y, v.z) != 0):
            b.check(Cat(*(_abs(u) >= floor_max for u in us)).any(),
                    f"normalize: max |u_i| >= {floor_max} (1/sqrt(3) - 1 ulp)")


# ----------------------------------------------------------------------- blend

def _plain_blend(b: Bench) -> None:
    """Assume a material without reflectivity in the modulate texture mode (where
    there are texture modes): colour = base T C + spec."""
    i = b.dut.i.payload
    with b.m.If(b.dut.i.valid):
        mat = b.dut.materials[i.material]
        b.assume(mat.reflectivity == 0, "no_reflectivity")
        if "texture_mode" in dict(mat.shape()):
            b.assume(mat.texture_mode == 0, "modulate")


def blend_black(b: Bench) -> None:
    """T = 0, spec = 0, no reflectivity: black, whatever base, C and Env."""
    from model.blend import CHANNELS, OUTPUT_FIELDS
    i, o = b.dut.i.payload, b.dut.o.payload
    _plain_blend(b)
    with b.m.If(b.dut.i.valid):
        for c in CHANNELS:
            b.assume((i[f"t{c}"] == 0) & (i[f"spec_{c}"] == 0), f"black_{c}")
    with _on_output(b, "blend_black"):
        for out in OUTPUT_FIELDS:
            b.check(o[out] == 0, f"blend: {out} = 0 for T = 0, spec = 0")


def blend_saturates(b: Bench) -> None:
    """spec >= 1.0 and no reflectivity: 255 (the sum saturates, nothing wraps),
    whatever base, T, C and Env."""
    from model.blend import CHANNELS, OUTPUT_FIELDS
    F = b.dut.params.color_frac
    v, o = b.shadow(), b.dut.o.payload
    _plain_blend(b)
    with _on_output(b, "blend_saturates"):
        for c, out in zip(CHANNELS, OUTPUT_FIELDS, strict=True):
            with b.m.If(v[f"spec_{c}"] >= 1 << F):
                b.check(o[out] == 255, f"blend: {out} = 255 for spec >= 1.0")


# ------------------------------------------------------------ depth/framebuffer

def depth_test_with(*, transparent: bool = True) -> Property:
    """:func:`depth_test` against a read port that is (or, to show the property can
    fail, is not) transparent for the depth write."""
    def prop(b: Bench) -> None:
        _depth_test(b, transparent)
    prop.__name__ = "depth_test" if transparent else "depth_test_not_transparent"
    return prop


def depth_test(b: Bench) -> None:
    """The depth buffer word at one symbolic address A (any initial depth; every other
    word free) behind a read port transparent for the write: each fragment at A passes
    iff its depth is below what the fragments before it left there."""
    _depth_test(b, True)


def _depth_test(b: Bench, transparent: bool) -> None:
    dut = b.dut
    p, i, o = dut.params, dut.i.payload, dut.o.payload
    xb, yb = p.x_bits, p.y_bits
    rd, wr, cw = dut.depth_read, dut.depth_write, dut.color_write
    A = b.free(unsigned(p.addr_bits), name="addr", constant=True)
    init = b.free(unsigned(24), name="init_depth", constant=True)
    other = b.free(unsigned(24), name="other_word")
    m = b.m
    # the memory word at A, and the read port (synchronous; transparent for wr)
    word, written = Signal(24, name="mem_a"), Signal(name="mem_a_written")
    mem_a = Mux(written, word, init)
    with m.If(wr.en & (wr.addr == A)):
        m.d.sync += [word.eq(wr.data), written.eq(1)]
    rd_a, rd_word = Signal(name="read_a"), Signal(24, name="read_word")
    with m.If(rd.en):
        m.d.sync += [rd_a.eq(rd.addr == A),
                     rd_word.eq(Mux(wr.en & (wr.addr == A) & transparent, wr.data, mem_a))]
    m.d.comb += rd.data.eq(Mux(rd_a, rd_word, other))
    # inputs inside the buffers (the model rejects others)
    with m.If(dut.i.valid):
        b.assume((i.x < (1 << xb)) & (i.y < (1 << yb)), "fragment_inside")
    # the reference: fragments in order of acceptance
    ref, ref_set = Signal(24, name="ref_a"), Signal(name="ref_a_set")
    ref_a = Mux(ref_set, ref, init)
    at_a = Cat(i.x[:xb], i.y[:yb]) == A
    expect = i.depth < ref_a
    take = dut.i.valid & dut.i.ready
    with m.If(take & at_a & expect):
        m.d.sync += [ref.eq(i.depth), ref_set.eq(1)]
    tag = Cat(dut.i.valid & at_a, expect)
    chain = b.delay_line(tag, dut.i.ready, dut.latency, name="depth_ref")
    frag1 = b.delay_line(i, dut.i.ready, 1, name="frag_ref")[0]
    with m.If(dut.o.valid & chain[-1][0]):
        b.check(o.passed == chain[-1][1], "depth: passed == depth < stored depth, in order")
    with m.If(~chain[0][0]):
        b.check(mem_a == ref_a, "depth: the word changes by exactly the passing fragments")
    b.check(wr.en == cw.en, "depth: depth and colour written together")
    with m.If(wr.en):
        b.check((wr.addr == cw.addr) & (wr.addr == Cat(frag1.x[:xb], frag1.y[:yb]))
                & (wr.data == frag1.depth)
                & (cw.data == Cat(frag1.red, frag1.green, frag1.blue)),
                "depth: the writes carry the fragment at stage 1")
    b.cover(dut.o.valid & chain[-1][0] & o.passed, "depth: a fragment at A passes")
    b.cover(dut.o.valid & chain[-1][0] & ~o.passed, "depth: a fragment at A fails")
    b.cover(take & at_a & b.past(take & at_a, name="take_a") & expect,
            "depth: back-to-back fragments at A, the second passing")


# ------------------------------------------------------------------- rasterizer

def rasterizer_flow(b: Bench) -> None:
    """No fragment without a record with rows taken since the unit was last idle;
    idle (``busy`` low) means no fragment and ready for a record."""
    r = b.dut
    i, o = r.i, r.o
    rows = (i.payload.rows_upper != 0) | (i.payload.rows_lower != 0)
    pending = Signal(name="record_pending")
    b.m.d.sync += pending.eq((_accepted(i) & rows) | (pending & r.busy))
    with b.m.If(o.valid):
        b.check(pending, "rasterizer: no fragment without a record")
    with b.m.If(~r.busy):
        b.check(~o.valid & i.ready, "rasterizer: idle: no fragment, ready")
    b.cover(_accepted(o), "rasterizer: a fragment leaves")
    b.cover(_accepted(i) & r.busy & o.valid, "rasterizer: a record taken while emitting")


class _CopiesAgree(wiring.Component):
    """``inner`` with its ports and one more output, ``copies_agree``, which a subclass
    drives (a bench sees only the ports of its design)."""

    def __init__(self, inner):
        self.inner, self.params, self.latency = inner, inner.params, inner.latency
        members = dict(inner.signature.members)
        members["copies_agree"] = wiring.Out(1)
        super().__init__(members)


class RasterizerCopies(_CopiesAgree):
    """A rasterizer whose ``copies_agree`` says that every copy of its control state
    (``Rasterizer.control_copies``, one per group of registers it drives) holds the
    value of the first."""

    def elaborate(self, platform):
        m = Module()
        m.submodules.inner = r = self.inner
        wiring.connect(m, wiring.flipped(self.i), r.i)
        wiring.connect(m, r.o, wiring.flipped(self.o))
        m.d.comb += [r.state.eq(self.state), self.busy.eq(r.busy)]
        same = [c == copies[0] for copies in r.control_copies().values() for c in copies[1:]]
        m.d.comb += self.copies_agree.eq(Cat(*same).all())
        return m


def rasterizer_copies_agree(b: Bench) -> None:
    """The rasterizer's copies of its control state agree (``RasterizerCopies``): with
    it, the stall rule is 2-inductive."""
    b.check(b.dut.copies_agree, "rasterizer: the copies of the control state agree")


def rasterizer_x_range(b: Bench) -> None:
    """Every fragment's x is within [0, x_max], for any record (spans are clamped)."""
    o = b.dut.o
    with b.m.If(o.valid):
        b.check(o.payload.x <= b.dut.state.x_max, "rasterizer: x <= x_max")
    b.cover(o.valid & (b.dut.state.x_max < 5) & b.past(o.valid, name="o_valid"),
            "rasterizer: two fragments on a narrow screen")


# --------------------------------------------------------------------- lighting

class LightingCredits(wiring.Component):
    """The lighting stage with its ports and seven more outputs from inside it, for the
    credit rule (``hdl/lighting.py``, "Flow"): ``count``, the pipeline's count of pixels
    taken and not yet out; ``pending``, the pixels in the pipeline that have a result
    to write (stage 1's pixel, the last rounds of stages 2-46, every valid item of
    47-52: only last rounds pass the accumulators); ``level``, the output FIFO's words;
    ``overflow``, a write the FIFO refused; ``credit``, the register ``i.ready`` is
    formed from; ``exit_valid``, the last stage's valid bit; and ``repeat_rule``, that
    the register ``repeat`` is stage 1's valid bit and not its last round. The pipeline
    is built when the unit elaborates, so this wrapper elaborates it itself and reads it
    (``inner._pipe``, ``inner._last``, ``inner._repeat``)."""

    def __init__(self, inner):
        self.inner, self.params, self.latency = inner, inner.params, inner.latency
        members = dict(inner.signature.members)
        credits = range(OUTPUT_CREDITS + 1)
        members.update(count=wiring.Out(credits), pending=wiring.Out(credits),
                       level=wiring.Out(range(OUTPUT_CREDITS + 2)), overflow=wiring.Out(1),
                       exit_valid=wiring.Out(1), credit=wiring.Out(1),
                       repeat_rule=wiring.Out(1))
        super().__init__(members)

    def elaborate(self, platform):
        m = Module()
        m.submodules.inner = self.inner.elaborate(platform)
        self.inner._MustUse__used = True  # elaborated just above, not through Fragment.get
        wiring.connect(m, wiring.flipped(self.i), self.inner.i)
        wiring.connect(m, self.inner.o, wiring.flipped(self.o))
        mine = {path: value for path, _, value in self.signature.flatten(self)}
        for path, member, value in self.inner.signature.flatten(self.inner):
            if path[0] in ("i", "o"):
                continue
            if member.flow == wiring.In:
                m.d.comb += value.eq(mine[path])
            else:
                m.d.comb += mine[path].eq(value)
        pipe, last = self.inner._pipe, self.inner._last
        v = pipe.valid
        # stage s's valid bit is v[s - 1]; last[s - 1] is stage s's "last round" (1..46)
        terms = [v[0], *(v[s - 1] & last[s - 1] for s in range(2, 47)),
                 *(v[s - 1] for s in range(47, self.latency + 1))]
        m.d.comb += [self.count.eq(pipe.count), self.pending.eq(sum(terms)),
                     self.level.eq(pipe.out_fifo.level), self.overflow.eq(pipe.overflow),
                     self.exit_valid.eq(v[-1]), self.credit.eq(pipe.credit),
                     self.repeat_rule.eq(self.inner._repeat == (v[0] & ~last[0]))]
        return m


def lighting_credits(b: Bench) -> None:
    """The credit rule's invariant: the count is the pixels in the pipeline that have a
    result to write plus the words in the output FIFO, and the FIFO never refuses a
    write (a pixel is taken only while the count is below its words); and the register
    ``repeat`` that ``i.ready`` is formed from agrees with the valid bit and round it
    stands for (the induction needs it: a free ``repeat`` would issue rounds of no
    pixel). By 1-induction: at every clock, unbounded (a full FIFO is 63 pixels and
    some 120 clocks deep, beyond a BMC of the stage)."""
    dut = b.dut
    b.check(dut.count == dut.pending + dut.level,
            "lighting: the count is the pixels in the pipeline plus the FIFO's words")
    b.check(~dut.overflow, "lighting: the output FIFO never refuses a write")
    b.check(dut.credit == (dut.count < OUTPUT_CREDITS),
            "lighting: the credit register is the count's compare")
    b.check(dut.repeat_rule, "lighting: repeat is stage 1's valid bit and not its last round")


def _lighting_rounds(b: Bench, dut) -> Signal:
    """K from the state ports, as documented: per channel c the lights c, c + C, ...
    count 1 when enabled in directphong mode, one more when a spot light; K = the
    largest count, at least 1."""
    from model.lighting import LIGHTS
    p = dut.params
    C = p.light_channels
    direct = dut.mode == 0
    k = Signal(range(p.max_rounds + 1), name="ref_rounds")
    counts = []
    for c in range(C):
        n = 0
        for light in range(c, LIGHTS, C):
            rec = dut.lights[light]
            n = n + Mux(rec.enabled & direct, 1 + rec.spot, 0)
        counts.append(n)
    best = Value.cast(1)
    for n in counts:
        best = Mux(n > best, n, best)
    b.m.d.comb += k.eq(best)
    return k


class _Schedule:
    """The lighting stage's reference schedule (see the module text): no pixel in the
    first STATE_SETTLE clocks after reset, nor while OUTPUT_CREDITS pixels are taken and
    not yet out of ``o`` (a count of its own); a stage-1 register that holds each pixel
    for K clocks, then a delay line of L - 1 stages of "last round" bits, all loading
    at every clock (the stage never stalls; its results wait in the output FIFO)."""

    def __init__(self, b: Bench, dut):
        m, L = b.m, dut.latency
        i, o = dut.i, dut.o
        self.rounds = k = _lighting_rounds(b, dut)
        clocks = Signal(range(_LIGHTING_SETTLE + 1), name="ref_clocks")
        self.settled = settled = clocks == _LIGHTING_SETTLE
        with m.If(~settled):
            m.d.sync += clocks.eq(clocks + 1)
        count = _count(b, _accepted(i), _accepted(o), 8, "ref_count")
        self.full = count >= OUTPUT_CREDITS
        v1 = Signal(name="ref_v1")
        r1 = Signal(range(dut.params.max_rounds), name="ref_round1")
        repeat = v1 & (r1 != k - 1)
        self.ready = ~repeat & settled & ~self.full
        with m.If(repeat):
            m.d.sync += r1.eq(r1 + 1)
        with m.Else():
            m.d.sync += [v1.eq(i.valid & self.ready), r1.eq(0)]
        self.out = b.delay_line(v1 & (r1 == k - 1), Const(1, 1), L - 1, name="ref_out")[-1]


def lighting_issue(b: Bench) -> None:
    """``i.ready`` is the reference schedule's at every clock: a pixel is taken, then
    K - 1 clocks refuse the next (K from the state ports)."""
    dut = b.dut
    s = _Schedule(b, dut)
    b.check(dut.i.ready == s.ready, "lighting: i.ready: one pixel per K clocks")
    b.cover(dut.i.valid & ~dut.i.ready & s.settled & (s.rounds >= 3),
            "lighting: a pixel refused while the one before has rounds to go")


def lighting_schedule(b: Bench) -> None:
    """``i.ready`` and the last stage's valid bit (``LightingCredits.exit_valid``: the
    write into the output FIFO, whose rule is Amaranth's ``SyncFIFOBuffered``) are the
    reference schedule's at every clock."""
    dut = b.dut
    s = _Schedule(b, dut)
    b.check(dut.i.ready == s.ready, "lighting: i.ready: one pixel per K clocks")
    b.check(dut.exit_valid == s.out,
            "lighting: each pixel's last round leaves the pipeline once, L + K - 1 clocks "
            "after it was taken")
    done = _accepted(dut.o)
    before = Signal(name="delivered_before")
    b.m.d.sync += before.eq(before | done)
    b.cover(done & (s.rounds == 1) & before, "lighting: a pixel of one round after another")
    b.cover(done & (s.rounds >= 3) & before,
            "lighting: a pixel of three or more rounds after another")


# ------------------------------------------------------------ the credit span

class CreditSpanHarness(wiring.Component):
    """A ``CreditSpan`` (``hdl/credit_span.py``) around a delay line of ``latency``
    clocks, a stand-in for its stages: ``i`` is the span's entry, ``o`` its exit;
    ``in_line``, the valid bits in the delay line; ``go`` (high by default) advances the
    line, and while it is low the line holds, as stages stalled by a test's stall gates
    would (the pipeline's never are); ``fifo_depth`` replaces the FIFO (a seeded bug: too
    short for the credits). Also used by ``tests/test_credit_span.py``."""

    def __init__(self, latency: int = 4, credits: int = 7, width: int = 16,
                 fifo_depth: int | None = None):
        from amaranth.lib import stream

        from hdl.block_fifo import BlockFIFO
        from hdl.credit_span import CreditSpan
        self.span = CreditSpan(unsigned(width), unsigned(width), credits)
        if fifo_depth is not None:
            self.span.fifo._MustUse__used = True  # replaced, never elaborated
            self.span._rule.fifo = BlockFIFO(width=width, depth=fifo_depth)
        self.span_latency, self.credits = latency, credits
        super().__init__({"i": wiring.In(stream.Signature(unsigned(width))),
                          "o": wiring.Out(stream.Signature(unsigned(width))),
                          "in_line": wiring.Out(range(latency + 1)),
                          "go": wiring.In(1, init=1)})

    def elaborate(self, platform):
        m = Module()
        m.submodules.span = span = self.span
        wiring.connect(m, wiring.flipped(self.i), span.entry)
        wiring.connect(m, span.exit, wiring.flipped(self.o))
        valid, payload = span.first.valid, span.first.payload
        bits = []
        for k in range(self.span_latency):
            v, d = Signal(name=f"line_valid{k}"), Signal.like(payload, name=f"line{k}")
            with m.If(self.go):
                m.d.sync += [v.eq(valid), d.eq(payload)]
            valid, payload = v, d
            bits.append(v)
        while len(bits) > 1:  # a tree of sums (one long sum is too deep for the simulator)
            bits = [bits[k] + bits[k + 1] if k + 1 < len(bits) else bits[k]
                    for k in range(0, len(bits), 2)]
        m.d.comb += [span.first.ready.eq(self.go), span.last.valid.eq(valid & self.go),
                     span.last.payload.eq(payload), self.in_line.eq(bits[0] if bits else 0)]
        return m


def span_credits(b: Bench) -> None:
    """The credit span's invariant: the count is the fragments in the span plus the
    FIFO's words, the FIFO never refuses a write, the credit register is the count's
    compare; with the stand-in's stalls too. By 2-induction: at every clock, unbounded."""
    dut = b.dut
    span = dut.span
    b.check(span.count == dut.in_line + span.fifo.level,
            "span: the count is the fragments in the span plus the FIFO's words")
    b.check(span.count <= dut.credits, "span: the count within the credits")
    b.check(~span.overflow, "span: the FIFO never refuses a write")
    b.check(span.credit == (span.count < dut.credits),
            "span: the credit register is the count's compare")
    b.cover(span.count == dut.credits, "span: every credit taken")


class BlockFIFOHarness(wiring.Component):
    """A ``BlockFIFO`` (``hdl/block_fifo.py``) with its ports free. ``produce_init``
    starts the write pointer elsewhere: a seeded bug, after which the pointers meet
    while the memory holds words."""

    def __init__(self, depth: int = 6, width: int = 2, produce_init: int = 0):
        from hdl.block_fifo import BlockFIFO
        self.fifo = BlockFIFO(width=width, depth=depth)
        if produce_init:
            self.fifo.produce = Signal.like(self.fifo.produce, init=produce_init,
                                            name="produce")
        super().__init__({"w_en": wiring.In(1), "w_data": wiring.In(width),
                          "r_en": wiring.In(1), "w_rdy": wiring.Out(1),
                          "r_rdy": wiring.Out(1), "r_data": wiring.Out(width)})

    def elaborate(self, platform):
        m = Module()
        m.submodules.fifo = f = self.fifo
        m.d.comb += [f.w_en.eq(self.w_en), f.w_data.eq(self.w_data), f.r_en.eq(self.r_en),
                     self.w_rdy.eq(f.w_rdy), self.r_rdy.eq(f.r_rdy), self.r_data.eq(f.r_data)]
        return m


def block_fifo_pointers(b: Bench) -> None:
    """``BlockFIFO``'s pointer invariant: the write pointer is the read pointer plus the
    memory's words (modulo its size). It makes :func:`block_fifo_no_collision` inductive."""
    f = b.dut.fifo
    words = f.depth - 1
    ahead = f.consume + f.inner_level
    b.check(f.inner_level <= words, "block fifo: the memory's words within its size")
    b.check(f.consume < words, "block fifo: the read pointer within the memory")
    b.check(f.produce == Mux(ahead >= words, ahead - words, ahead),
            "block fifo: the write pointer is the read pointer plus the memory's words")


def block_fifo_no_collision(b: Bench) -> None:
    """What lets ``BlockFIFO`` mark its memory ``no_rw_check``: it never reads the word
    it writes in the same clock (so a DP16KD, which promises nothing then, needs no
    collision logic)."""
    f = b.dut.fifo
    b.check(~(f.write & f.read & (f.produce == f.consume)),
            "block fifo: never reads the word it writes")
    b.cover(f.write & f.read & (f.inner_level == f.depth - 2),
            "block fifo: a write and a read with one word free")
    b.cover(~f.w_rdy, "block fifo: full")


BLOCK_FIFO_PROPERTIES = (block_fifo_pointers, block_fifo_no_collision)


# ------------------------------------------------------------ fragment stages

def side_order(b: Bench) -> None:
    """With a sequence number in ``x``, the k-th result carries the k-th fragment's:
    the side data leaves with its own fragment, once, in order."""
    i, o = b.dut.i, b.dut.o
    w = len(i.payload.x)
    n_in = Signal(w, name="seq_in")
    n_out = Signal(w, name="seq_out")
    b.m.d.sync += [n_in.eq(n_in + _accepted(i)), n_out.eq(n_out + _accepted(o))]
    with b.m.If(i.valid):
        b.assume(i.payload.x == n_in, "x_is_the_sequence_number")
    with b.m.If(o.valid):
        b.check(o.payload.x == n_out, "fragment: side data leaves with its own fragment")
    b.cover(_accepted(o) & (n_out == 2), "fragment: a third result")


def fifo_never_full(b: Bench) -> None:
    """The side FIFO never holds the input back: ``i.ready`` is the unit's; covered
    with as many fragments in flight as the unit has stages."""
    st = b.dut.inner
    b.check(st.i.ready == st.unit.i.ready, "fragment: the side FIFO never stalls the input")
    n = _count(b, _accepted(st.i), _accepted(st.o), 8, "fifo_in_flight")
    b.cover(n == st.latency, "fragment: as many in flight as the unit has stages")


# ---------------------------------------------------------------- whole pipeline

def _streams(core) -> list[tuple[str, object]]:
    out = [("rasterizer", core.rasterizer.o), ("perspective", core.perspective.o)]
    for name, st in core.stages.items():
        if name == "lighting":
            out.append(("span_exit", core.span.exit))
        if name in core.skids:
            out.append((f"skid_{name}", core.skids[name].o))
        out.append((name, st.o))
    return out


def top_valid_held(*, cover_inside: bool, cover_out: bool) -> Property:
    """Every stream inside the pipeline and its output: valid held while stalled
    (valid and ready only: the payload halves are each stage's own ``stall_rule``);
    covers (a stall ends) on the rasterizer's and the perspective unit's outputs
    (``cover_inside``) and on the pipeline's (``cover_out``). Every ready inside comes
    from the output's, or from the lighting stage taking a pixel every K clocks, so
    the first stall anywhere is some 60 clocks deep, the first output some 145."""
    def prop(b: Bench) -> None:
        for name, s in _streams(b.dut):
            stall_rule_at(lambda b, s=s: s, name, payload=False,
                          cover=cover_inside and name in ("rasterizer", "perspective"))(b)
        stall_rule_at(lambda b: b.dut.o, "out", payload=False, cover=cover_out)(b)
    prop.__name__ = "top_valid_held"
    return prop


def top_flow(b: Bench) -> None:
    """Fragments in flight (out of the rasterizer, not yet out of the pipeline) never
    negative, and none out without one in flight; none out of the rasterizer without
    a record since it was last idle; ``busy`` low: nothing in flight, no output."""
    core = b.dut
    rast, o = core.rasterizer, core.o
    n = _count(b, _accepted(rast.o), _accepted(o), 16, "top_in_flight")
    b.check(n >= 0, "top: in flight >= 0")
    with b.m.If(o.valid):
        b.check(n >= 1, "top: no output without a fragment in flight")
    rec = rast.i  # the records as the rasterizer takes them
    rows = (rec.payload.rows_upper != 0) | (rec.payload.rows_lower != 0)
    pending = Signal(name="record_pending")
    b.m.d.sync += pending.eq((_accepted(rec) & rows) | (pending & rast.busy))
    with b.m.If(rast.o.valid):
        b.check(pending, "top: no fragment without a record")
    with b.m.If(~core.busy):
        b.check((n == 0) & ~o.valid & ~rast.busy, "top: idle: nothing in flight")
    b.cover(rast.o.valid & rast.o.ready, "top: a fragment enters the pipeline")


# ------------------------------------------------------------------- the checks

def _fixed_stage_checks(name: str, invariants=(), *, params=()) -> list[Check]:
    """The stream rules of a fixed-latency stage, as the units' (``<stage>.stall_rule``:
    stall and ready rule, 2-induction; ``<stage>.stream``: ready rule, occupancy and
    fixed latency on valid and ready, BMC to latency + 4), and one check per entry
    ``(label, properties, options)`` of ``invariants``, BMC to latency + 2 (options:
    ``long``, ``pins``: ports tied to constants, see :class:`Pinned`; ``params``: other
    widths; ``note``)."""
    L = _stage_latency(name)

    def make(pins=None):
        if pins:
            return lambda **kw: Pinned(stage(name, **kw), **pins)
        return lambda **kw: stage(name, **kw)

    rules = (ready_rule, occupancy, fixed_latency)
    out = [Check(f"{name}.stall_rule", name, (ready_rule, stall_rule), L + 2, induction=2,
                 make=make(), params=params),
           Check(f"{name}.stream", name, rules, L + 4, smtbmc_args=CONTROL_ARGS,
                 make=make(), params=params)]
    for label, props, opts in invariants:
        pins = opts.get("pins")
        out.append(Check(f"{name}.{label}", name, tuple(props), L + 2,
                         make=make(pins), params=opts.get("params", params),
                         long=opts.get("long", False), note=opts.get("note", ""),
                         design=f"pins={sorted(pins.items())}" if pins else ""))
    return out


#: Perspective state: every attribute linear.
_ALL_LINEAR = 0
#: A narrow rasterizer (16 x 16 screen, 6-bit edge x, 8-bit Bresenham terms).
_RAST_NARROW = (("pixel_bits", 4), ("x_bits", 6), ("err_bits", 8), ("acc_bits", 8),
                ("frag_bits", 4))
#: A narrow normaliser (8-bit components, S1.8 result, 2 x 32 table rows).
_NORM_NARROW = (("width", 8), ("out_frac", 8), ("index_bits", 5))


STAGE_CHECKS: tuple[Check, ...] = (
    *_fixed_stage_checks("perspective", [
        ("pass_through", (perspective_pass_through,), {"long": True, "note": "11 CPU s"}),
        ("linear", (perspective_linear,), {"pins": {"state": _ALL_LINEAR}, "long": True,
                                           "note": "35 CPU s"}),
        ("no_reciprocal", (perspective_no_reciprocal,), {"long": True, "note": "116 CPU s"}),
    ]),
    *_fixed_stage_checks("bump", [
        ("invariants", (bump_invariants,), {}),
        ("zero_map", (bump_zero_map,), {"long": True, "note": "4 CPU s"}),
    ]),
    *_fixed_stage_checks("texture_sampler", [
        ("invariants", (texture_invariants,), {}),
        ("filter", (texture_filter,), {}),
    ]),
    *_fixed_stage_checks("cube_sampler", [
        ("invariants", (cube_invariants,), {"long": True, "note": "18 CPU s"}),
        ("filter", (cube_filter,), {"long": True, "note": "34 CPU s"}),
    ]),
    *_fixed_stage_checks("normalize", [
        ("flags", (normalize_flags,), {"long": True, "note": "18 CPU s"}),
        ("magnitude_narrow", (normalize_magnitude,), {
            "long": True, "params": _NORM_NARROW,
            "note": "48 CPU s; at the default widths z3 gave no answer in 400 s"}),
    ]),
    *_fixed_stage_checks("blend", [
        ("black", (blend_black,), {"long": True, "note": "25 CPU s"}),
        ("saturates", (blend_saturates,), {"long": True, "note": "28 CPU s"}),
    ]),
    *_fixed_stage_checks("depth_framebuffer"),
    Check("depth_framebuffer.depth_test", "depth_framebuffer", (depth_test,), 8,
          make=lambda **kw: stage("depth_framebuffer", **kw), reset="low"),
    # the rasterizer: one record, many fragments
    Check("rasterizer.stall_rule", "rasterizer", (stall_rule, rasterizer_copies_agree), 6,
          induction=2, make=lambda **kw: RasterizerCopies(stage("rasterizer", **kw))),
    Check("rasterizer.flow", "rasterizer", (rasterizer_flow,), 10,
          make=lambda **kw: stage("rasterizer", **kw)),
    Check("rasterizer.x_range_narrow", "rasterizer", (rasterizer_x_range,), 12,
          make=lambda **kw: stage("rasterizer", **kw), params=_RAST_NARROW, long=True,
          note="10 CPU s before the four-stage rasterizer (fdcc11e); since, no answer "
               "in 16 min"),
    Check("rasterizer.x_range", "rasterizer", (rasterizer_x_range,), 10,
          make=lambda **kw: stage("rasterizer", **kw), long=True,
          note="51 CPU s before the four-stage rasterizer (fdcc11e); not rerun since"),
    # lighting: one pixel per K clocks
    # deep enough for the cover: the first result leaves the output FIFO and stalls
    Check("lighting.stall_rule", "lighting", (stall_rule, lighting_credits),
          _stage_latency("lighting") + 5 + _LIGHTING_SETTLE,
          induction=2,
          make=lambda **kw: LightingCredits(stage("lighting", **kw)), long=True,
          note="145.7 s at depth 60 (90eb0c2, with the stall enable's copies); without "
               "the enable (output FIFO, credits), at 63 the cover 'a stall ends' was out "
               "of reach; at 66 proven in 902.5 s (2d9db87, the machine loaded)"),
    Check("lighting.credits", "lighting", (lighting_credits,), 2, induction=1,
          smtbmc_args=CONTROL_ARGS, make=lambda **kw: LightingCredits(stage("lighting", **kw))),
    # (the schedule takes its first pixel STATE_SETTLE clocks after reset)
    Check("lighting.issue", "lighting", (lighting_issue,), 12 + _LIGHTING_SETTLE,
          smtbmc_args=CONTROL_ARGS, make=lambda **kw: stage("lighting", **kw)),
    # deep enough for a pixel of up to 8 rounds to leave (L + K - 1 clocks)
    Check("lighting.schedule", "lighting", (lighting_schedule,),
          _stage_latency("lighting") + 8 + _LIGHTING_SETTLE,
          smtbmc_args=CONTROL_ARGS, make=lambda **kw: LightingCredits(stage("lighting", **kw)),
          long=True,
          note="211 s at depth 59 (--unroll --noincr; incrementally, 600 s without an "
               "answer at depth 48); at depth 66 (90eb0c2) no answer in 1,800 s"),
    # the credit span of VisaPlusCore, around a 4-clock stand-in, 7 credits: the FIFO's
    # level register then has no values past its depth (other credits would need the
    # FIFO's own invariant, block_fifo_pointers, in the induction)
    Check("credit_span.credits", "credit_span", (stall_rule, span_credits), 12, induction=2,
          make=lambda **kw: CreditSpanHarness(**kw), cache=False,
          note="the span's stages are a delay line here: the invariant holds for any "
               "stages that pass every fragment (one out for one in, none held)"),
    # the block FIFO's memory read and write never meet (words 5: the wrapping pointer;
    # 8: a power of two); its ports free at every clock
    Check("block_fifo.no_collision", "block_fifo", BLOCK_FIFO_PROPERTIES, 12,
          induction=2, params=(("depth", 6),), make=lambda **kw: BlockFIFOHarness(**kw),
          state="free", cache=False),
    Check("block_fifo.no_collision_pow2", "block_fifo", BLOCK_FIFO_PROPERTIES, 12,
          induction=2, params=(("depth", 9),), make=lambda **kw: BlockFIFOHarness(**kw),
          state="free", cache=False),
    # the fragment stages of VisaPlusCore: a delay line and a FIFO for the side data
    Check("fragment.sideband_stall_rule", "fragment", (ready_rule, stall_rule), 13,
          induction=2, make=lambda **kw: _fragment_stage("reflect", **kw), design="reflect",
          long=True, note="6 CPU s"),
    Check("fragment.sideband", "fragment", (ready_rule, occupancy, fixed_latency, side_order),
          15, make=lambda **kw: _fragment_stage("reflect", **kw), smtbmc_args=CONTROL_ARGS,
          design="reflect"),
    Check("fragment.fifo", "fragment", (ready_rule, side_order, fifo_never_full),
          ARCTAN_LATENCY + 8,
          make=_fifo_stage, smtbmc_args=CONTROL_ARGS, cache=False, long=True,
          note="15 CPU s (tests/test_formal.py checks the order with a 2-deep FIFO)"),
    Check("fragment.fifo_stall_rule", "fragment", (stall_rule,), ARCTAN_LATENCY + 8,
          make=_fifo_stage,
          cache=False, long=True, note="6 CPU s"),
    # deep enough for the cover: as many fragments in flight as the stage has stages
    Check("fragment.lighting_fifo", "fragment", (fifo_never_full,),
          _stage_latency("lighting") + 8 + _LIGHTING_SETTLE,
          make=lambda **kw: _fragment_stage("lighting", **kw), smtbmc_args=CONTROL_ARGS,
          cache=False, long=True,
          note="100.7 s at depth 66 (90eb0c2); with side_order too: no answer at the "
               "first result in 15 min"),
    # the whole pipeline
    Check("visaplus.valid_held", "visaplus",
          (top_valid_held(cover_inside=False, cover_out=False),), 2, induction=2,
          make=_core, cache=False,
          note="2-induction: at every clock, unbounded (the first stall inside is ~96 "
               "clocks deep, beyond any BMC here, so no cover; tests/test_formal.py "
               "seeds a bug in the blend stage that it must report); with the output's "
               "payload half too, the induction gave no answer in 10 min"),
    Check("visaplus.flow", "visaplus",
          (top_valid_held(cover_inside=False, cover_out=False), top_flow), 6, make=_core,
          cache=False, long=True, note="about 30 s, mostly converting the whole core"),
    Check("visaplus.deep", "visaplus",
          (top_valid_held(cover_inside=False, cover_out=False), top_flow), 40,
          make=_core_one_row, smtbmc_args=CONTROL_ARGS, long=True, cache=False,
          note="measured (load 7): BMC to 40 clocks 8 min, to 50 18 min, clock 51 no "
               "answer in 10 min more; the first stall inside (~96 clocks) and the first "
               "output (~145) are beyond z3 here"),
)
