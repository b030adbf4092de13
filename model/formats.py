"""Every fixed-point format of the VISA+ datapath, defined once.

Both ``hdl/`` and ``model/`` take their widths from here: a unit's parameter object
(``model/<unit>.py``) is built from these defaults, validated, and handed to the
Amaranth component of the same name, which derives every port shape from it.

Conventions, for every format in the project
--------------------------------------------
* A format is ``Fixed(width, frac, signed)``: the integer *code* ``c`` stands for the
  real value ``c * 2**-frac``. Signed formats are two's complement.
  Names follow the Q notation: ``S2.14`` is signed, 16 bits, 14 of them fraction
  (range [-2, 2)); ``UQ1.15`` is unsigned, 16 bits, 15 of them fraction (range [0, 2)).
* Rounding, wherever bits are dropped: to nearest, ties away from zero
  (:func:`round_shift`). It is symmetric, so ``f(-x) == -f(x)`` holds for odd
  functions (the arctan ROM, the face coordinates, the reflected ray).
* Saturation: a result outside its format is clamped to the nearest end of the range
  and, where the unit has one, a flag says so. Nothing in the datapath wraps.
* Every multiplier has operands of at most 18 bits each (one ECP5 MULT18X18D, which
  takes signed or unsigned 18-bit operands); units validate their widths against it.
  A product with an operand of at most FABRIC_MUL_BITS bits is built in the fabric.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "DSP_OPERAND_BITS",
    "FABRIC_MUL_BITS",
    "FACE_COORD",
    "PHONG_N",
    "PHONG_X",
    "PHONG_Y",
    "PLANE_ACC_BITS",
    "PLANE_FRAG_BITS",
    "RAY_MANT",
    "RECIP_IN",
    "RECIP_MANT",
    "VECTOR",
    "Fixed",
    "bit_length",
    "check_width",
    "leading_zeros",
    "round_half_up",
    "round_shift",
    "round_shift_by",
    "saturate",
]

#: The attribute planes of ``model/rasterizer.py``: each accumulator has PLANE_ACC_BITS
#: (A) two's-complement bits and a fragment carries its top PLANE_FRAG_BITS (F) to the
#: perspective unit. F sets how far q may fall inside one triangle before the 18-bit
#: (A q) operand loses bits (the paper's "extra precision bits"); A - F = 8 guard bits
#: keep the walk's error (the steps' rounding over 2 + width + height steps) within a few
#: fragment LSBs. Measured (``python -m model.perspective --frag-bits 40,32,30,28``:
#: 12 random scenes, near/far up to 2**16, 512 x 384, A = F + 8), the largest error of an
#: attribute other than depth is 1.59 ulp at F = 40 and at 32, 1.61 at 30, 2.48 at 28.
#: So 32 and 40: 2 bits above that knee, and 17 planes x 8 bits fewer in the rasterizer
#: and the perspective unit than 40 and 48 (issue 5's LUT budget).
PLANE_ACC_BITS = 40
PLANE_FRAG_BITS = 32

#: Widest multiplier operand that fits one ECP5 MULT18X18D.
DSP_OPERAND_BITS = 18
#: A product whose narrower operand has at most this many bits is built from LUTs and
#: carry chains (``hdl.pipeline.StallPipeline.product``), not a MULT18X18D: such a product uses a
#: small corner of the block's 18 x 18, and the whole pipeline has more products than
#: the LFE5U-85F has blocks (issue 5). Seven bits: the bilinear weights of the 256 x 256
#: texture and bump maps (5 bits) and blend's 7 x 8 limb products.
FABRIC_MUL_BITS = 7


@dataclass(frozen=True)
class Fixed:
    """A fixed-point number format: code ``c`` means ``c * 2**-frac``."""

    width: int
    frac: int
    signed: bool

    def __post_init__(self):
        for name in ("width", "frac"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool):
                raise TypeError(f"Fixed.{name} must be an int, not {value!r}")
        if not isinstance(self.signed, bool):
            raise TypeError(f"Fixed.signed must be a bool, not {self.signed!r}")
        if self.width < 1 + self.signed:
            raise ValueError(f"Fixed.width must be at least {1 + self.signed}, not {self.width}")

    @property
    def min_code(self) -> int:
        return -(1 << (self.width - 1)) if self.signed else 0

    @property
    def max_code(self) -> int:
        return (1 << (self.width - 1)) - 1 if self.signed else (1 << self.width) - 1

    @property
    def ulp(self) -> float:
        return 2.0 ** -self.frac

    @property
    def int_bits(self) -> int:
        """Integer bits, sign bit excluded."""
        return self.width - self.frac - self.signed

    def __str__(self) -> str:
        return f"{'S' if self.signed else 'UQ'}{self.int_bits}.{self.frac}"

    def describe(self) -> str:
        lo = self.min_code * self.ulp
        hi = self.max_code * self.ulp
        kind = "signed" if self.signed else "unsigned"
        return f"{self} ({self.width}-bit {kind}, ulp 2^-{self.frac}, range [{lo:g}, {hi:g}])"

    def to_float(self, codes) -> np.ndarray:
        return np.asarray(codes, dtype=np.float64) * self.ulp

    def from_float(self, values, *, clamp: bool = False) -> np.ndarray:
        """Nearest code (ties away from zero); out of range raises unless ``clamp``."""
        scaled = np.asarray(values, dtype=np.float64) * (1 << self.frac)
        codes = np.sign(scaled) * np.floor(np.abs(scaled) + 0.5)
        if clamp:
            codes = np.clip(codes, self.min_code, self.max_code)
        elif np.any(codes < self.min_code) or np.any(codes > self.max_code):
            bad = np.asarray(values, dtype=np.float64).ravel()[
                ((codes < self.min_code) | (codes > self.max_code)).ravel()][0]
            raise ValueError(f"value {bad!r} is outside format {self.describe()}")
        return codes.astype(np.int64)

    def check_codes(self, codes, what: str = "value") -> np.ndarray:
        """Raise ``ValueError`` if any code does not fit this format."""
        codes = np.asarray(codes)
        if codes.size and (codes.min() < self.min_code or codes.max() > self.max_code):
            raise ValueError(
                f"{what} has codes in [{codes.min()}, {codes.max()}], outside "
                f"[{self.min_code}, {self.max_code}] of format {self.describe()}")
        return codes


def round_shift(x, shift):
    """``x / 2**shift`` rounded to nearest, ties away from zero, on integer arrays.

    ``shift`` may be an array (one shift per element) and may be 0. Works on int64
    arrays and on object arrays of Python ints (for products wider than 63 bits).

    int64 with shifts in [0, 62] takes a fast path with the same bits as the general
    one (tests/test_model_speed_exactness.py): the bias ``half - (x < 0)`` is formed
    from the sign word ``x >> 63`` (0 or -1) as ``(2**s + (x >> 63)) >> 1``, which is
    also 0 for s = 0, and added in wrap-around int64 arithmetic, whose sums do not
    depend on the order of the additions.
    """
    x = np.asarray(x)
    if x.dtype == np.int64:
        fast = _round_shift_int64(x, shift)
        if fast is not None:
            return fast
    return _round_shift_general(x, shift)


def _round_shift_int64(x: np.ndarray, shift):
    """round_shift of an int64 array, or None where the shifts are not all in [0, 62]."""
    if x.ndim == 0:
        return None
    if isinstance(shift, (int, np.signedinteger)) and not isinstance(shift, bool):
        s = int(shift)
        if s == 0:
            return x + 0
        if not 0 < s <= 62:
            return None
        t = x >> 63
        t += x
        t += 1 << (s - 1)
        t >>= s
        return t
    shift = np.asarray(shift)
    if shift.dtype != np.int64 or shift.size == 0:
        return None
    if shift.ndim == 0:
        return _round_shift_int64(x, int(shift))
    if (np.broadcast_shapes(x.shape, shift.shape) != x.shape
            or shift.min() < 0 or shift.max() > 62):
        return None
    # bias = (2**s - (x < 0)) >> 1: 2**(s-1) - (x < 0) where s > 0, and 0 where s == 0
    t = x >> 63                        # -1 where x < 0, else 0
    t += 1 << shift
    t >>= 1
    t += x
    t >>= shift
    return t


def round_shift_by(x, shift, pow2):
    """``round_shift(x, shift)`` for an int64 array x and int64 shifts the caller knows
    to be in [0, 62], with ``pow2 = 1 << shift`` formed once for many x: the int64 fast
    path's formula, so the same bits."""
    t = x >> 63
    t += pow2
    t >>= 1
    t += x
    t >>= shift
    return t


def round_half_up(x, shift: int):
    """``round_shift(x, shift)`` for int64 codes the caller knows to be >= 0 and an int
    shift in [0, 62]: ties away from zero are ties upwards there, (x + 2**(s-1)) >> s
    (the fast path's formula with the sign word 0)."""
    if shift == 0:
        return x + 0
    t = x + (1 << (shift - 1))
    t >>= shift
    return t


def _round_shift_general(x, shift):
    """The definition of round_shift, for any integer dtype (object arrays too)."""
    x = np.asarray(x)
    shift = np.asarray(shift)
    one = np.ones_like(x)
    half = np.where(shift > 0, one << np.maximum(shift - 1, 0), 0)
    neg = (x < 0).astype(x.dtype) if x.dtype != object else np.where(x < 0, 1, 0)
    return (x + half - np.where(shift > 0, neg, 0)) >> shift


def bit_length(a, *, nonnegative: bool = False) -> np.ndarray:
    """Bit length of |a| (0 for 0) of int64 codes: ``np.frexp(a.astype(float64))[1]``.

    Read from the biased exponent field of the same float64 values, so it equals the
    frexp exponent for every int64 input (int64 -> float64 never gives a subnormal, an
    infinity or a NaN), and the true bit length wherever |a| < 2**53 (exact there).
    ``nonnegative``: the caller knows a >= 0, so the sign bit is 0 and needs no mask.
    """
    e = np.asarray(a, dtype=np.int64).astype(np.float64).view(np.int64) >> 52
    if not nonnegative:
        e &= 0x7FF
    e -= 1022
    return np.maximum(e, 0)


def leading_zeros(v, width: int) -> np.ndarray:
    """Leading zeros of the low ``width`` bits of int64 codes (``width`` for 0), as the
    per-bit priority encoder of the hardware; width <= 53 (the masked value is then
    exact in float64, see :func:`bit_length`)."""
    if not 1 <= width <= 53:
        raise ValueError(f"leading_zeros width must be in [1, 53], not {width}")
    m = np.asarray(v, dtype=np.int64) & ((1 << width) - 1)
    return width - bit_length(m, nonnegative=True)


def saturate(x, fmt: Fixed):
    """Clamp integer codes to ``fmt``; returns (codes, overflowed)."""
    x = np.asarray(x)
    over = (x < fmt.min_code) | (x > fmt.max_code)
    return np.clip(x, fmt.min_code, fmt.max_code), over


def check_width(name: str, value, *, lo: int, hi: int) -> int:
    """Validate an integer width parameter with a message naming it and its range."""
    if not isinstance(value, int) or isinstance(value, bool):
        raise TypeError(f"{name} must be an int, not {type(value).__name__} {value!r}")
    if not lo <= value <= hi:
        raise ValueError(f"{name} must be in [{lo}, {hi}], not {value}")
    return value


# The project's named formats (defaults). Units derive the rest of their widths from
# their own parameters, documented in each unit's module.

#: Direction vectors in world coordinates (normal N, N' after bump, eye vector E).
#: One integer bit above the sign, so an unnormalised N + A P up to |2| fits.
VECTOR = Fixed(16, 14, True)  # S1.14, range [-2, 2)

#: Cube-face coordinate minor/|major|, and the arctan ROM's input and output: [-1, 1].
FACE_COORD = Fixed(16, 14, True)  # S1.14, so that both -1 and +1 are exact

#: DirectPhong base x = cos(angle) in [0, 1]; codes above 1.0 saturate to 1.0.
PHONG_X = Fixed(16, 15, False)  # UQ1.15
#: DirectPhong exponent n in [0, 128], step 1/16; codes above 128 saturate to 128.
PHONG_N = Fixed(12, 4, False)  # UQ8.4
#: DirectPhong result x**n in [0, 1].
PHONG_Y = Fixed(16, 15, False)  # UQ1.15

#: Reciprocal divider input: an unsigned integer code Q (a q = 1/w with F fraction bits
#: is the code Q = q * 2**F; the result then carries an extra 2**F, see reciprocal.py).
RECIP_IN = Fixed(24, 0, False)
#: Reciprocal divider output mantissa, in [1, 2): 1/Q = mant * 2**exp.
RECIP_MANT = Fixed(18, 17, False)  # UQ1.17

#: Reflected ray R, block floating point: three signed mantissas sharing one exponent.
RAY_MANT = Fixed(18, 0, True)


# ---------------------------------------------------------------------------------------
# Pixel pipeline formats (each stage documents which fields it reads and writes).
# Fragment fields after perspective correction ("WC", world/eye coordinates).

#: Pixel coordinates, 0 .. 4095.
PIXEL = Fixed(12, 0, False)
#: Sub-pixel vertex coordinates in screen space: 8 fraction bits (as Direct3D 11 and
#: Vulkan ask), guard band of +-8192 pixels around the origin.
SUBPIXEL = Fixed(22, 8, True)  # S13.8
#: Depth in [0, 1] (near plane 0, far plane 1), one 24-bit depth-buffer word.
DEPTH = Fixed(24, 24, False)  # UQ0.24
#: Texture and bump-map coordinates, in map repeats (the map wraps at integers).
TEXCOORD = Fixed(18, 13, True)  # S4.13, range [-16, 16)
#: Eye-space position, scene units scaled by the host so that the scene fits.
POSITION = Fixed(18, 8, True)  # S9.8, range [-512, 512)
#: Vertex colour and material colour terms, [0, 1] with headroom for sums.
COLOR = Fixed(12, 11, False)  # UQ1.11
#: Bump perturbation P = (du, dv) as stored in the bump map.
BUMP = Fixed(8, 7, True)  # S0.7, range [-1, 1)
#: Bump alignment matrix A (3x2, per triangle, amplitude folded in).
BUMP_MATRIX = Fixed(16, 14, True)  # S1.14
#: Map texels: RGB, 8 bits a channel.
TEXEL_CHANNEL = Fixed(8, 8, False)  # UQ0.8
