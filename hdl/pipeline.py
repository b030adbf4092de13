"""The stall rule every VISA+ unit shares, and the helpers that build it.

Every unit is a fully pipelined datapath of ``latency`` register stages with one
global enable, ``en = ~o.valid | o.ready``, which is also ``i.ready``: one result per
clock when the output is not stalled, and when it is, every stage holds. The whole
rule is modelled cycle by cycle in ``model/pipeline.py``.

The enable reaches every register of the unit, and in a big unit that one net is the
slowest path. (Copies of the enable, each from its own copy of the valid chain and
driving its own group of registers, were an option here until the units that needed
them left the stall rule: the pipeline's credit span and the lighting stage's credits
below, which need no enable at all.)

``i.ready`` depends combinationally on ``o.ready`` (no skid buffer); a chain of units
therefore has one ready path through all of them. That is cheap and exact at unit
level; the pixel pipeline decides where to cut the path with skid buffers.

With ``credits`` the pipeline never stalls: its registers load at every clock (no
enable at all), its last stage writes into an output FIFO, and the unit takes a new
item only while fewer than ``credits`` items are in it or in the FIFO (a registered
count, so ``i.ready`` is a register and ``o.ready`` only reaches the FIFO's read side
and the count). In the lighting stage, 14,000 register bits, the enable from
``o.ready`` was the limiting path however it was copied.

Multiplies: ``pipe.mul`` is a product with its operands and its result registered,
which on ECP5 becomes one MULT18X18D holding both registers (``hdl/ecp5.py``) when the
pipeline is built with the unit's ``platform``; it refuses an operand wider than 18
bits. ``pipe.product`` is a product that takes a fixed number of clocks with at most
one carry chain in each: ``pipe.mul`` (then delay registers) for a MULT18X18D, or, for
an operand of at most ``FABRIC_MUL_BITS`` bits, the shift-and-add sum as a tree of
two-operand adders with a register after each level. (Yosys maps a plain ``a * b`` to
a MULT18X18D used combinationally, its registers in the fabric, even a 5 x 9 one.)
Tables: ``pipe.rom`` reads a ROM through a register (on ECP5 the DP16KD's own).
"""

from amaranth.hdl import Cat, Const, Mux, Signal, Value, ValueCastable
from amaranth.utils import ceil_log2

from hdl.credit_span import CreditedFIFO
from hdl.ecp5 import registered_delay, registered_mul, registered_rom
from model.formats import FABRIC_MUL_BITS

__all__ = ["StallPipeline", "fabric_tree_levels", "product_stages", "uses_dsp_block"]


class StallPipeline:
    """Valid bits and the global enable of a stall pipeline.

    Parameters
    ----------
    m : Module
    i, o : stream interfaces of the component (``i`` flipped)
    latency : int
        Register stages from ``i`` to ``o``.
    platform : optional
        The ``platform`` the unit's ``elaborate`` received. It only decides how
        :meth:`mul` is built (``hdl/ecp5.py``: an ECP5 primitive or its behavioural
        twin); behaviour is the same either way.
    qualify : int, optional
        A stage index k (into ``valid``): a pipeline whose later stages carry only some
        of its items. Stage k's valid bit is then stage k - 1's AND ``qualifier``, a
        signal the unit drives with a value of stage k - 1 (the lighting stage: only a
        pixel's last round goes past its accumulators). An item so dropped still
        advances; it just no longer holds the pipeline when ``o`` is not ready.
    credits : int, optional
        A pipeline that never stalls (see the module text): ``en`` is the constant 1,
        the last stage writes into a first-word-fall-through FIFO
        (``hdl.block_fifo.BlockFIFO``, Amaranth's ``SyncFIFOBuffered`` clock for clock, of
        depth ``credits + 1``: an item
        written is at ``o`` two clocks later), and ``credit`` is high while fewer
        than ``credits`` items are counted in the unit. The unit drives the valid
        chain's input ``i.valid`` itself (high only for an item it may issue) and
        ``take`` (an item that will leave enters: the count's increment); ``i.ready``
        is ``credit``.

    Members
    -------
    en : Signal
        The enable of every register of the pipeline (a register built around it
        takes this one); also ``i.ready``. With ``credits``: Const(1).
    valid : Signal(latency)
        The valid bit of each stage.
    out : the last stage's payload, which the unit drives: ``o.payload``, or with
        ``credits`` the FIFO's input.
    credit, take : Signal, with ``credits`` only (see above); ``count``: the items
        in the unit and its FIFO; ``overflow``: a write the FIFO refused (never, by the
        count: a formal check asserts it).
    """

    def __init__(self, m, i, o, latency: int, *, platform=None, qualify=None,
                 credits=None):
        if latency < 1:
            raise ValueError(f"latency must be at least 1, not {latency}")
        if qualify is not None and not 1 <= qualify < latency:
            raise ValueError(f"qualify must be a stage index in [1, {latency}), "
                             f"not {qualify}")
        if credits is not None and (not isinstance(credits, int) or credits < 1):
            raise ValueError(f"credits must be a positive int, not {credits!r}")
        self.m = m
        self.platform = platform
        self.latency, self.qualify = latency, qualify
        self.credits = credits
        self.qualifier = Signal(name="qualifier") if qualify is not None else None
        self._i_valid = i.valid
        self.valid = Signal(latency, name="valid")
        if credits is None:
            self.en = Signal(name="en")
            m.d.comb += self.en.eq(~self.valid[-1] | o.ready)
            with m.If(self.en):
                m.d.sync += self.valid.eq(self._shifted())
            m.d.comb += [i.ready.eq(self.en), o.valid.eq(self.valid[-1])]
            self.out = getattr(o, "payload", None)  # (a bare valid/ready end has none)
            return
        self.en = Const(1, 1)
        m.d.sync += self.valid.eq(self._shifted())
        self.out = Signal(o.payload.shape(), name="out")
        rule = CreditedFIFO(len(Value.cast(self.out)), credits)
        m.submodules.out_fifo = self.out_fifo = rule.fifo
        self.credit, self.count, self.overflow = rule.credit, rule.count, rule.overflow
        self.take = Signal(name="take")
        m.d.comb += i.ready.eq(self.credit)
        rule.connect(m, take=self.take, w_valid=self.valid[-1], w_data=self.out, o=o)

    def _shifted(self) -> Value:
        """The valid chain's next value when the pipeline advances."""
        valid = self.valid
        if self.qualify is None:
            return Cat(self._i_valid, valid[:-1])
        q = self.qualify
        return Cat(self._i_valid, valid[:q - 1], valid[q - 1] & self.qualifier, valid[q:-1])

    def reg(self, value, *, name: str, shape=None, keep=False) -> Signal:
        """A register of ``value`` that loads when the pipeline advances.

        A struct view keeps its layout (the register is a view of the same layout).
        ``keep``: a copy of another register (to split a fanout) that synthesis must
        not merge with it: the signal carries Yosys's ``keep`` attribute, which
        ``hdl.synth`` puts on the flip-flops that drive it (Yosys merges registers of
        the same input and enable otherwise; a flow of one's own must do the same).
        """
        if shape is None:
            shape = value.shape() if isinstance(value, ValueCastable) else Value.cast(value).shape()
        sig = Signal(shape, name=name, attrs={"keep": 1} if keep else {})
        with self.m.If(self.en):
            self.m.d.sync += sig.eq(value)
        return sig

    def delay(self, value, cycles: int, *, name: str) -> Value:
        """``value`` delayed by ``cycles`` enabled clocks (0 gives ``value`` itself)."""
        for k in range(cycles):
            value = self.reg(value, name=f"{name}_d{k + 1}")
        return value

    def ram_delay(self, value, cycles: int, *, name: str) -> Signal:
        """``value`` delayed by ``cycles`` enabled clocks as :meth:`delay` gives it, in
        block RAM (:func:`hdl.ecp5.registered_delay`; on ECP5 a DP16KD per 18 bits), for
        a long delay of many bits: the same values at every clock from power-up; after
        a reset in mid-run, stale words for ``cycles`` clocks, while no valid bit is set
        that could read them."""
        value = Value.cast(value)
        return registered_delay(self.m, value, cycles, en=self.en, name=name,
                                platform=self.platform)

    def mul(self, a, b, *, name: str, shape=None) -> Signal:
        """``reg(reg(a) * reg(b))``: the product two enabled clocks after ``a``, ``b``.

        So where a unit had operand registers ``x = reg(u)``, ``y = reg(v)`` and
        ``reg(x * y)``, it writes ``mul(u, v)``: the same latency and cycle
        behaviour, and on ECP5 the two operand registers become the DSP's input
        registers and the product register its output register
        (:func:`hdl.ecp5.registered_mul`). ``x`` and ``y`` may stay as well where other
        logic reads them (the DSP then holds a copy). Operands: at most 18 bits each;
        ``shape``: of the result (default the exact product).
        """
        return registered_mul(self.m, a, b, en=self.en, name=name,
                              platform=self.platform, shape=shape)

    def product(self, a, b, *, name: str, stages: int, shape=None) -> Signal:
        """``a * b``, registered ``stages`` enabled clocks after ``a`` and ``b``, with at
        most one carry chain between two registers.

        Where :func:`uses_dsp_block` says a MULT18X18D, this is :meth:`mul` (two clocks,
        the DSP's own registers) followed by ``stages - 2`` delay registers. Otherwise
        the partial products ``a b_k 2**k`` (one per bit of the narrower operand; a
        signed operand's top bit weighs ``-2**(n-1)``) are summed as a tree of
        two-operand adders, a register after each level: ``fabric_tree_levels(n)``
        clocks, then delay registers up to ``stages``. The same value as ``a * b``
        either way; ``shape``: of the result (default the exact product shape; a
        narrower one truncates as an assignment does).
        """
        a, b = Value.cast(a), Value.cast(b)
        exact = (a * b).shape()
        shape = exact if shape is None else shape
        if uses_dsp_block(len(a), len(b)):
            if stages < 2:
                raise ValueError(f"{name}: a MULT18X18D product takes 2 clocks, not {stages}")
            value = self.delay(self.mul(a, b, name=f"{name}_mul"), stages - 2,
                               name=f"{name}_pad")
            result = Signal(shape, name=name)
            self.m.d.comb += result.eq(value)
            return result
        if len(a) < len(b):
            a, b = b, a
        n = len(b)
        if n == 0:
            raise ValueError(f"{name}: a product with a 0-bit operand")
        levels = fabric_tree_levels(n)
        if levels > stages:
            raise ValueError(f"{name}: a fabric product of a {n}-bit operand takes "
                             f"{levels} clocks, not {stages}")
        # (value, is subtracted); the one subtracted term first, so that it pairs with a
        # positive one at the first level and no level needs a negation of its own
        terms = [(Mux(b[k], a, 0) << k, b.shape().signed and k == n - 1)
                 for k in range(n)]
        terms.sort(key=lambda t: not t[1])
        level = 0
        while level == 0 or len(terms) > 1:
            merged = []
            for j in range(0, len(terms), 2):
                if j + 1 == len(terms):
                    v, neg = terms[j]
                    if neg:  # only a 1-bit signed operand: its one term, negated
                        v, neg = -v, False
                else:
                    (x, x_neg), (y, y_neg) = terms[j], terms[j + 1]
                    v, neg = (y - x if x_neg else x - y if y_neg else x + y), False
                # a partial sum is a times a value in b's range: it fits the exact shape
                merged.append((self.reg(v, name=f"{name}_t{level}_{j // 2}", shape=exact),
                               neg))
            terms = merged
            level += 1
        value = terms[0][0]
        for k in range(stages - levels):
            value = self.reg(value, name=f"{name}_pad{k + 1}")
        result = Signal(shape, name=name)
        self.m.d.comb += result.eq(value)
        return result

    def rom(self, contents, addr, *, name: str, shape) -> Signal:
        """``contents[addr]`` two enabled clocks after ``addr``: a ``Memory`` read port
        (``en`` = the pipeline's) and a register of its data.

        So where a unit read a table at the address register ``x = reg(u)`` and
        registered the word, it writes ``rom(contents, u)``: the same latency, and on
        ECP5 the word comes from the DP16KD's own output register
        (:func:`hdl.ecp5.registered_rom`). ``contents``: integer codes of ``shape``
        (a plain shape or a struct layout; a struct layout gives a view).
        """
        return registered_rom(self.m, contents, addr, en=self.en,
                              name=name, shape=shape, platform=self.platform)


def fabric_tree_levels(n: int) -> int:
    """Clocks of :meth:`StallPipeline.product` in the fabric for a narrower operand of
    ``n`` bits: the levels of a two-operand adder tree over ``n`` terms (at least 1)."""
    return max(1, ceil_log2(n))


def product_stages(a_bits: int, b_bits: int) -> int:
    """The fewest clocks :meth:`StallPipeline.product` takes for operands this wide."""
    if uses_dsp_block(a_bits, b_bits):
        return 2
    return fabric_tree_levels(min(a_bits, b_bits))


def uses_dsp_block(a_bits: int, b_bits: int) -> bool:
    """Whether :meth:`StallPipeline.product` of operands this wide is a MULT18X18D (else
    an adder tree in the fabric)."""
    return min(a_bits, b_bits) > FABRIC_MUL_BITS
