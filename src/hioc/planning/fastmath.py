"""Small compiled helpers the kernels inline: memory prefetch hints and a ``log`` that the compiler
can vectorise (numba calls the C library's, one value at a time).

:func:`neg_log` is Cephes' rational approximation (S. L. Moshier, *Methods and Programs for
Mathematical Functions*, 1989) written with bit operations instead of ``frexp``, so a loop over an
array of them compiles to SIMD code: on the 2-core AMD EPYC (AVX2) about 3x less time than numba's
``np.log`` (4M values 11 vs 32 ms). Within 2 ulp of numpy's, tested; the solvers' tolerances are
1e-8 and above. (An ``exp`` of the same kind was 6x faster but differed from the C library's in the
last bit for 14% of arguments, which broke exact results such as the log-probability 0 of a graph's
only path; the kernels keep the C library's ``exp``.)
"""

from __future__ import annotations

from llvmlite import ir
from numba import njit
from numba import types as nb_types
from numba.core import cgutils
from numba.extending import intrinsic

__all__ = ["PREFETCH_ROWS", "neg_log", "prefetch", "prefetch_span"]


@intrinsic
def prefetch(typingctx, array, index):
    """Ask the CPU to bring ``array[index]`` into its caches now, without waiting (a hint, LLVM's
    ``llvm.prefetch``; a no-op where the CPU has no such instruction). For loops whose next
    addresses are known a few iterations ahead but are scattered (rows of a CSR read in another
    order than they are stored): the loads then overlap instead of waiting one after another.
    ``index`` must lie within ``array`` (callers check it)."""
    if not isinstance(array, nb_types.Array) or not isinstance(index, nb_types.Integer):
        return None
    sig = nb_types.void(array, index)

    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        ptr = cgutils.get_item_pointer(
            context, builder, signature.args[0], ary, [args[1]], wraparound=False
        )
        i8p, i32 = ir.IntType(8).as_pointer(), ir.IntType(32)
        fnty = ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32])
        # named for the IR layer's pointers ("p0i8" typed, "p0" opaque); LLVM remangles as needed
        fn = builder.module.declare_intrinsic("llvm.prefetch", [i8p], fnty)
        # read, keep in all cache levels, data cache
        builder.call(fn, [builder.bitcast(ptr, i8p), i32(0), i32(3), i32(1)])
        return context.get_dummy_value()

    return sig, codegen


PREFETCH_ROWS = 8
"""How many rows ahead the row-gathering kernels prefetch (8-16 measured best on the 4.2M-edge
roadmap; 2 already halves the search's time)."""


@njit(cache=True, inline="always")
def prefetch_span(array, start, stop):
    """:func:`prefetch` every cache line (64 bytes) of ``array[start:stop]`` (clipped to the array)."""
    stop = min(stop, array.size)
    if start >= stop:
        return
    step = max(1, 64 // array.itemsize)
    for k in range(start, stop, step):
        prefetch(array, k)
    prefetch(array, stop - 1)


# ---------------------------------------------------------------------------------------- log
@intrinsic
def _bits(typingctx, x):
    """The IEEE-754 bits of a float64 as an int64."""
    if not isinstance(x, nb_types.Float):
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))

    return nb_types.int64(nb_types.float64), codegen


@intrinsic
def _from_bits(typingctx, x):
    """The float64 whose IEEE-754 bits are the int64 ``x``."""
    if not isinstance(x, nb_types.Integer):
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return nb_types.float64(nb_types.int64), codegen


_SQRT_HALF = 0.70710678118654752440
_TINY = 2.2250738585072014e-308  # smallest normal float64
_MANTISSA = (1 << 52) - 1
_HALF_EXPONENT = 1022 << 52  # the exponent bits of [0.5, 1)


@njit(cache=True, inline="always", error_model="numpy")
def neg_log(z):
    """``-log(z)`` for ``z >= 0`` (``inf`` at 0 and for NaN, ``-inf`` at ``inf``), branch-free
    (Cephes ``log``: ``z = m 2^e`` with ``m`` in ``[sqrt(1/2), sqrt(2))``, ``log(1 + x) = x - x^2 / 2
    + x^3 P(x) / Q(x)`` for ``x = m - 1``; subnormal ``z`` are scaled by ``2^54`` first)."""
    small = z < _TINY
    y = z * 18014398509481984.0 if small else z  # 2**54
    b = _bits(y)
    e = (b >> 52) - 1022 - (54 if small else 0)
    m = _from_bits((b & _MANTISSA) | _HALF_EXPONENT)  # in [0.5, 1)
    low = m < _SQRT_HALF
    e = e - 1 if low else e
    x = (m + m - 1.0) if low else (m - 1.0)
    fe = float(e)
    xx = x * x
    p = (((((1.01875663804580931796e-4 * x + 4.97494994976747001425e-1) * x
            + 4.70579119878881725854e0) * x + 1.44989225341610930846e1) * x
          + 1.79368678507819816313e1) * x + 7.70838733755885391666e0)  # fmt: skip
    q = (((((x + 1.12873587189167450590e1) * x + 4.52279145837532221105e1) * x
           + 8.29875266912776603211e1) * x + 7.11544750618563894466e1) * x
         + 2.31251620126765340583e1)  # fmt: skip
    w = x * (xx * p / q) - fe * 2.121944400546905827679e-4 - 0.5 * xx
    out = -((x + w) + fe * 0.693359375)
    if not z > 0.0:  # 0 and NaN: infinitely expensive
        out = float("inf")
    if z == float("inf"):
        out = -float("inf")
    return out
