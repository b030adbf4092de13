"""The VISA+ pixel pipeline: triangle setup records in, depth-tested pixels out.

``VisaPlusCore`` chains the stages (``model/render.py`` chains their models the same
way, so the two frames are equal bit for bit):

    Rasterizer -> Perspective -> BumpEngine -> ReflectedRay -> TextureSampler(u, v)
    -> CubeSampler environment(R) -> CubeSampler diffuse(N') -> CubeSampler specular(R)
    -> Lighting -> Blend -> DepthFramebuffer

Each stage after the perspective unit is a ``FragmentStage``: it takes its fields from
the fragment by name and the rest travel around it (a delay line on the unit's own
enable, or for the variable-rate lighting stage a FIFO). The units from the perspective
unit to the specular sampler (``CREDIT_SPAN``) never stall: a ``CreditSpan``
(``hdl/credit_span.py``) takes a fragment from the rasterizer into the perspective unit
only while it has a credit and collects the specular sampler's output in a FIFO that
the lighting stage reads, whose ``i.ready`` is a register of its own. Blend and the
frame buffer stall with the pipeline's output, each behind a skid buffer
(``hdl/skid.py``), so that no ready path runs through more than one stage's enable.
The maps, the depth buffer and the frame buffer are outside the core, behind memory
ports (the paper's separate memory chips); ``VisaPlusSim`` adds them as memories, a
loader and a scan-out, for simulation.
"""

from amaranth.hdl import Module, Signal, unsigned
from amaranth.lib import data, memory, stream, wiring
from amaranth.lib.wiring import In, Out

from hdl.blend import Blend
from hdl.bump import BumpEngine
from hdl.credit_span import CreditSpan, credits_for
from hdl.cube_sampler import CubeSampler
from hdl.depth_framebuffer import DepthFramebuffer
from hdl.fragment import FragmentStage, layout_fields
from hdl.lighting import Lighting
from hdl.perspective import Perspective
from hdl.rasterizer import Rasterizer
from hdl.reflect import ReflectedRay
from hdl.skid import SkidBuffer
from hdl.texture_sampler import TextureSampler
from model.formats import DEPTH
from model.lighting import OUTPUT_CREDITS
from model.render import PipelineParams

__all__ = ["CREDIT_SPAN", "MAP_BANKS", "SHADING_UNITS", "SKID_BEFORE", "VisaPlusCore",
           "VisaPlusSim", "build_unit"]

#: The banked map memories, in the order of ``VisaPlusSim``'s memory numbers
#: (memory 4 k + b is bank b of map k; then the depth buffer and the frame buffer).
MAP_BANKS = ("bump", "texture", "environment", "diffuse", "specular")
DEPTH_MEMORY = 4 * len(MAP_BANKS)
COLOR_MEMORY = DEPTH_MEMORY + 1

#: The side channel of the lighting stage holds as many fragments as the stage can (its
#: credits: ``model.lighting.OUTPUT_CREDITS``), one more for a round number.
LIGHTING_FIFO_DEPTH = OUTPUT_CREDITS + 1

#: The units after the perspective unit, in pipeline order.
SHADING_UNITS = ("bump", "reflect", "texture", "environment", "diffuse", "specular",
                 "lighting", "blend", "framebuffer")

#: The units that never stall, in a ``CreditSpan`` between the rasterizer and the
#: lighting stage (which takes one pixel in K clocks). As stall-enabled stages they
#: had a skid buffer each (without them the lighting stage's ``i.ready`` reached the
#: enable of every stage before it in one combinational chain across the die: nextpnr's
#: estimate for the placed pipeline, 22.7 MHz; with the skids, 57.8), 1,900 LUT4 and
#: 3,740 FF at b86eab7. The perspective unit joined them at the front: its stall enable,
#: ``o.valid`` to the load enables of its 8,800 flip-flops, was its limit as a stage
#: (a3459da, ``stage_perspective`` seed 2); in the span ``o.ready`` is 1 and the enable
#: a constant. Its credits are those of the span without it (``credits_for``: 256).
CREDIT_SPAN = ("perspective", "bump", "reflect", "texture", "environment", "diffuse",
               "specular")

#: The stages with a skid buffer before them: those after the lighting stage, which
#: stall with the pipeline's output (``VisaPlusSim``'s is always ready, a memory port
#: need not be). The lighting stage's ``i.ready`` is its credit register (and its side
#: FIFO's ``w_rdy``, a compare of that FIFO's level register), which nothing after it
#: reaches, so it needs none.
SKID_BEFORE = ("blend", "framebuffer")


def build_unit(name: str, params: PipelineParams):
    """A fresh unit of the pipeline (``rasterizer``, ``perspective`` or one of
    ``SHADING_UNITS``) as :class:`VisaPlusCore` builds it from ``params``."""
    p, sp = params, params.stage_params()
    builders = {
        "rasterizer": Rasterizer,
        "perspective": Perspective,
        "bump": lambda: BumpEngine(map_width=sp["bump"].map_width,
                                   map_height=sp["bump"].map_height),
        "reflect": ReflectedRay,
        "texture": lambda: TextureSampler(map_width=sp["texture"].map_width,
                                          map_height=sp["texture"].map_height),
        "environment": lambda: CubeSampler(role="environment", face_size=p.cube_size),
        "diffuse": lambda: CubeSampler(role="diffuse", face_size=p.cube_size),
        "specular": lambda: CubeSampler(role="specular", face_size=p.cube_size),
        "lighting": lambda: Lighting(light_channels=p.light_channels),
        "blend": Blend,
        "framebuffer": lambda: DepthFramebuffer(x_bits=p.x_bits, y_bits=p.y_bits),
    }
    if name not in builders:
        raise ValueError(f"unknown pipeline unit {name!r}; the units are "
                         f"{', '.join(builders)}")
    return builders[name]()


class VisaPlusCore(wiring.Component):
    """The pipeline without its memories.

    Parameters
    ----------
    params : model.render.PipelineParams
        Map sizes, frame-buffer size, light channels.

    Members
    -------
    i : ``In(stream.Signature(Rasterizer.input_layout))``
        Triangle setup records (``model/setup.py``).
    o : ``Out(stream.Signature(DepthFramebuffer.output_layout))``
        Every fragment after its depth test (``passed``); ignore it or count it.
    busy : ``Out(1)``
        A record or a fragment is still in the pipeline.
    <stage>_state, materials, lights, global_ambient, mode : per-frame state (see each
        stage); hold constant during a frame.
    <map>_banks : ``Out(read port).array(4)`` for the bump map, the texture and the
        environment, diffuse and specular cubes (``MAP_BANKS``).
    depth_read, depth_write, color_write : the buffers' ports (see DepthFramebuffer).
    """

    def __init__(self, params: PipelineParams | None = None):
        self.params = p = params or PipelineParams()
        self.rasterizer = build_unit("rasterizer", p)
        self.perspective = build_unit("perspective", p)
        self.units = {name: build_unit(name, p) for name in SHADING_UNITS}
        frag = layout_fields(self.perspective.output_layout)
        drops = {
            "bump": ["s", "t", "a00", "a10", "a20", "a01", "a11", "a21", "persp_clamped"],
            "reflect": ["ex", "ey", "ez"],
            "texture": ["u", "v"],
            "environment": [],
            "diffuse": [],
            "specular": [],
            "lighting": ["nx", "ny", "nz", "rx", "ry", "rz", "px", "py", "pz", "dr", "dg",
                         "db", "sr", "sg", "sb", "exp", "zero", "bump_clamped"],
            "blend": ["base_r", "base_g", "base_b", "spec_r", "spec_g", "spec_b", "tr", "tg",
                      "tb", "cr", "cg", "cb", "er", "eg", "eb", "material"],
            "framebuffer": None,  # everything but the unit's own fields
        }
        self.stages = {}
        self.skids = {}
        span_shapes = [self.perspective.input_layout]
        for name, unit in self.units.items():
            if name == "lighting":
                span_shapes.append(data.StructLayout(frag))
            if name in SKID_BEFORE:
                self.skids[name] = SkidBuffer(data.StructLayout(frag))
            drop = drops[name]
            if drop is None:
                drop = [f for f in frag if f not in layout_fields(unit.input_layout)]
            stage = FragmentStage(unit, frag, drop=drop,
                                  fifo_depth=LIGHTING_FIFO_DEPTH if name == "lighting" else None)
            self.stages[name] = stage
            frag = stage.out_fields
        #: the credits keep the span at one fragment per clock (``credits_for``)
        assert CREDIT_SPAN[0] == "perspective"
        self.span_latency = self.perspective.latency + sum(
            self.stages[name].latency for name in CREDIT_SPAN[1:])
        self.span = CreditSpan(*span_shapes, credits=credits_for(self.span_latency))
        light = self.units["lighting"]
        members = {
            "i": In(stream.Signature(self.rasterizer.input_layout)),
            "o": Out(stream.Signature(self.units["framebuffer"].output_layout)),
            "busy": Out(1),
            "rasterizer_state": In(self.rasterizer.state_layout),
            "perspective_state": In(self.perspective.state_layout),
            "materials": In(light.materials.shape()),
            "lights": In(light.lights.shape()),
            "global_ambient": In(light.global_ambient.shape()),
            "mode": In(1),
        }
        for name in MAP_BANKS:
            unit = self.units[name]
            members[f"{name}_state"] = In(unit.state_layout)
            members[f"{name}_banks"] = Out(unit.banks[0].signature).array(4)
        fb = self.units["framebuffer"]
        for port in ("depth_read", "depth_write", "color_write"):
            members[port] = fb.signature.members[port]
        super().__init__(members)

    def elaborate(self, platform):
        m = Module()
        m.submodules.rasterizer = rast = self.rasterizer
        m.submodules.perspective = persp = self.perspective
        for name, stage in self.stages.items():
            m.submodules[name] = stage
        for name, skid in self.skids.items():
            m.submodules[f"skid_{name}"] = skid
        m.submodules.span = span = self.span
        wiring.connect(m, wiring.flipped(self.i), rast.i)
        wiring.connect(m, rast.o, span.entry)
        wiring.connect(m, span.first, persp.i)

        def feed(prev, nxt):  # a stream into the next, field by field
            m.d.comb += [nxt.valid.eq(prev.valid), prev.ready.eq(nxt.ready)]
            for k in layout_fields(nxt.payload.shape()):
                m.d.comb += getattr(nxt.payload, k).eq(getattr(prev.payload, k))

        prev = persp.o
        for name, stage in self.stages.items():
            if name == "lighting":
                feed(prev, span.last)
                prev = span.exit
            if name in self.skids:
                feed(prev, self.skids[name].i)
                prev = self.skids[name].o
            # (inside the span every ready is the span's last.ready, 1, through the stages'
            # enables: not forced, so that stall gates around a stage lose nothing)
            feed(prev, stage.i)
            prev = stage.o
        wiring.connect(m, prev, wiring.flipped(self.o))

        m.d.comb += [rast.state.eq(self.rasterizer_state),
                     persp.state.eq(self.perspective_state)]
        light, blend = self.units["lighting"], self.units["blend"]
        m.d.comb += [light.materials.eq(self.materials), light.lights.eq(self.lights),
                     light.global_ambient.eq(self.global_ambient), light.mode.eq(self.mode),
                     blend.materials.eq(self.materials)]
        for name in MAP_BANKS:
            unit = self.units[name]
            m.d.comb += unit.state.eq(getattr(self, f"{name}_state"))
            for k in range(4):
                wiring.connect(m, unit.banks[k], wiring.flipped(getattr(self, f"{name}_banks")[k]))
        fb = self.units["framebuffer"]
        for port in ("depth_read", "depth_write", "color_write"):
            wiring.connect(m, wiring.flipped(getattr(self, port)), getattr(fb, port))

        # Fragments in flight: counted in at the rasterizer, out at the last stage.
        in_flight = Signal(range(1 << 16), name="in_flight")
        enter = rast.o.valid & rast.o.ready
        leave = self.o.valid & self.o.ready
        m.d.sync += in_flight.eq(in_flight + enter - leave)
        m.d.comb += self.busy.eq(rast.busy | (in_flight != 0) | self.i.valid & self.i.ready)
        return m


LOAD_LAYOUT = data.StructLayout({"memory": unsigned(5), "addr": unsigned(20),
                                 "data": unsigned(24)})


class VisaPlusSim(wiring.Component):
    """The core with its memories, a loader and a frame-buffer scan-out.

    Members
    -------
    i : the core's setup-record stream.
    load : ``In(stream.Signature(LOAD_LAYOUT))``, always ready: writes word ``data``
        at ``addr`` of memory ``memory`` (4 k + b: bank b of ``MAP_BANKS[k]``;
        ``DEPTH_MEMORY``, ``COLOR_MEMORY``). Only while the pipeline is idle.
    dump : ``In(1)``: a pulse while ``busy`` is low starts the scan-out.
    background : ``In(24)``: RGB888 of pixels no fragment wrote (their depth is still
        the cleared all-ones, which no fragment can pass), so the frame buffer needs no
        clearing: only the depth buffer does (it starts cleared).
    pixels : ``Out(stream.Signature(unsigned(24)))``: the frame, in address order.
    busy : ``Out(1)``; fragments, passed : ``Out(32)`` counters since reset.
    The state ports of the core, unchanged.
    """

    def __init__(self, params: PipelineParams | None = None, *, map_init=None):
        self.core = VisaPlusCore(params)
        self.params = self.core.params
        #: {map name: [bank contents] * 4}: initial map memories (for simulators where
        #: loading through ``load`` would take too long); loads still work on top.
        self.map_init = map_init or {}
        members = {
            "i": In(stream.Signature(self.core.rasterizer.input_layout)),
            "load": In(stream.Signature(LOAD_LAYOUT)),
            "dump": In(1),
            "background": In(24),
            "pixels": Out(stream.Signature(unsigned(24))),
            "busy": Out(1),
            "fragments": Out(32),
            "passed": Out(32),
        }
        for name, member in self.core.signature.members.items():
            if name.endswith("_state") or name in ("materials", "lights", "global_ambient",
                                                   "mode"):
                members[name] = member
        super().__init__(members)

    def elaborate(self, platform):
        m = Module()
        m.submodules.core = core = self.core
        p = self.params
        wiring.connect(m, wiring.flipped(self.i), core.i)
        for name in self.signature.members:
            if name.endswith("_state") or name in ("materials", "lights", "global_ambient",
                                                   "mode"):
                m.d.comb += getattr(core, name).eq(getattr(self, name))
        ld = self.load.payload
        m.d.comb += self.load.ready.eq(1)
        # maps
        for k, name in enumerate(MAP_BANKS):
            for b in range(4):
                port = getattr(core, f"{name}_banks")[b]
                depth = 1 << len(port.addr)
                init = self.map_init.get(name, [[]] * 4)[b]
                mem = memory.Memory(shape=unsigned(len(port.data)), depth=depth, init=init)
                m.submodules[f"{name}_bank{b}"] = mem
                rd = mem.read_port()
                m.d.comb += [rd.addr.eq(port.addr), rd.en.eq(port.en), port.data.eq(rd.data)]
                wr = mem.write_port()
                m.d.comb += [wr.addr.eq(ld.addr), wr.data.eq(ld.data),
                             wr.en.eq(self.load.valid & (ld.memory == 4 * k + b))]
        # depth buffer: the core's port, and the loader's (never at the same time)
        pixels = 1 << (p.x_bits + p.y_bits)
        m.submodules.depth = depth = memory.Memory(shape=unsigned(24), depth=pixels,
                                                   init=[DEPTH.max_code] * pixels)
        d_wr = depth.write_port()
        load_depth = self.load.valid & (ld.memory == DEPTH_MEMORY)
        m.d.comb += [
            d_wr.addr.eq(core.depth_write.addr),
            d_wr.data.eq(core.depth_write.data),
            d_wr.en.eq(core.depth_write.en),
        ]
        with m.If(load_depth):
            m.d.comb += [d_wr.addr.eq(ld.addr), d_wr.data.eq(ld.data), d_wr.en.eq(1)]
        wiring.connect(m, depth.read_port(transparent_for=(d_wr,)), core.depth_read)
        d_scan = depth.read_port()
        # frame buffer: the core writes, the loader clears, the scan-out reads
        m.submodules.color = color = memory.Memory(shape=unsigned(24), depth=pixels, init=[])
        c_wr = color.write_port()
        load_color = self.load.valid & (ld.memory == COLOR_MEMORY)
        m.d.comb += [c_wr.addr.eq(core.color_write.addr), c_wr.data.eq(core.color_write.data),
                     c_wr.en.eq(core.color_write.en)]
        with m.If(load_color):
            m.d.comb += [c_wr.addr.eq(ld.addr), c_wr.data.eq(ld.data), c_wr.en.eq(1)]
        # scan-out: address counter -> read port -> pixels stream (one clock of latency)
        c_rd = color.read_port()
        scanning = Signal(name="scanning")
        addr = Signal(range(pixels + 1), name="scan_addr")
        have = Signal(name="scan_have")   # the read port holds the word at addr - 1
        advance = ~have | self.pixels.ready
        m.d.comb += [c_rd.addr.eq(addr), c_rd.en.eq(advance),
                     d_scan.addr.eq(addr), d_scan.en.eq(advance),
                     self.pixels.valid.eq(have)]
        with m.If(d_scan.data == DEPTH.max_code):
            m.d.comb += self.pixels.payload.eq(self.background)
        with m.Else():
            m.d.comb += self.pixels.payload.eq(c_rd.data)
        with m.If(advance):
            m.d.sync += have.eq(scanning & (addr < pixels))
            with m.If(scanning & (addr < pixels)):
                m.d.sync += addr.eq(addr + 1)
            with m.Elif(scanning):
                m.d.sync += scanning.eq(0)
        with m.If(self.dump & ~core.busy & ~scanning & ~have):
            m.d.sync += [scanning.eq(1), addr.eq(0)]
        # results are always taken; count them
        m.d.comb += core.o.ready.eq(1)
        with m.If(core.o.valid):
            m.d.sync += self.fragments.eq(self.fragments + 1)
            with m.If(core.o.payload.passed):
                m.d.sync += self.passed.eq(self.passed + 1)
        m.d.comb += self.busy.eq(core.busy | scanning | have)
        return m
