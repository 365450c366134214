"""A register-blocked dense layer (optionally with GELU fused), as explicit SIMD inside numba.

out = act(W x + b), W stored transposed (n_in, n_out) and C-contiguous, n_out a multiple of ``VEC``.

Why explicit vectors: numba's loop vectoriser follows LLVM's preference for 256-bit registers on
these Xeons and reloads and stores ``out`` on every pass over the inputs. Here a tile of
``TILE`` x ``VEC`` outputs (256 floats with AVX-512) lives in registers for the whole pass:

    for each output tile:   acc[0..TILE) = b[tile]                      (TILE vector registers)
        for j in 0..n_in:   acc[k] = fma(W[j, tile_k], broadcast(x[j]), acc[k])
        out[tile] = act(acc)

so the weights stream through once, one fused multiply-add per 16 weights, and nothing else touches
memory. On a 256 x 256 layer chain this is 2.1x the numba loop (measured, see ``bench sampler``).
Weights should be 64-byte aligned (``aligned``): an unaligned zmm load spans two cache lines, 25%
slower here. Emitted as LLVM IR through a numba intrinsic, so the callers stay cached numba code.
"""

from __future__ import annotations

import math

import llvmlite.binding as llvm
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

SQRT_HALF = 1.0 / math.sqrt(2.0)

# erf(x) ~ x P(x^2) / Q(x^2) on [-4, 4] (+-1 beyond in float32): the rational approximation used by
# Eigen/XLA for float erf; measured max |error| 6.5e-8 against math.erf. No exp, so it vectorises.
ERF_P = (
    -1.60960333262415e-02,
    -2.95459980854025e-03,
    -7.34990630326855e-04,
    -5.69250639462346e-05,
    -2.10102402082508e-06,
    2.77068142495902e-08,
    -2.72614225801306e-10,
)
ERF_Q = (
    -1.42647390514189e-02,
    -7.37332916720468e-03,
    -1.68282697438203e-03,
    -2.13374055278905e-04,
    -1.45660718464996e-05,
)


def _host_has_avx512() -> bool:
    llvm.initialize_native_target()
    return "+avx512f" in llvm.get_host_cpu_features().flatten().split(",")


# Lanes per vector and vectors per register tile: 16 x 16 zmm accumulators (of 32 registers) with
# AVX-512, 8 x 8 ymm (of 16) otherwise, leaving registers for the broadcast and the loads.
VEC, TILE = (16, 16) if _host_has_avx512() else (8, 8)
ALIGN = 64


def aligned(array: np.ndarray, align: int = ALIGN) -> np.ndarray:
    """A C-contiguous float32 copy of ``array`` whose data starts on an ``align``-byte boundary."""
    array = np.asarray(array, dtype=np.float32)
    buffer = np.empty(array.nbytes + align, dtype=np.uint8)
    start = (-buffer.ctypes.data) % align
    out = buffer[start : start + array.nbytes].view(np.float32).reshape(array.shape)
    out[...] = array
    return out


def _emit(context, builder, signature, args, gelu: bool):
    f32 = ir.FloatType()
    vty = ir.VectorType(f32, VEC)
    i32 = ir.IntType(32)
    arrays = [context.make_array(t)(context, builder, a) for t, a in zip(signature.args, args, strict=True)]
    w, b, x, out = arrays
    n_in, n_out = cgutils.unpack_tuple(builder, w.shape, 2)
    intp = n_out.type
    const = lambda v: ir.Constant(intp, v)  # noqa: E731
    splat = lambda v: ir.Constant(vty, [ir.Constant(f32, float(v))] * VEC)  # noqa: E731
    vfunc = lambda name, n: cgutils.get_or_insert_function(  # noqa: E731
        builder.module, ir.FunctionType(vty, [vty] * n), f"llvm.{name}.v{VEC}f32"
    )
    fma, vmin, vmax = vfunc("fma", 3), vfunc("minnum", 2), vfunc("maxnum", 2)

    zeros = ir.Constant(ir.VectorType(i32, VEC), [0] * VEC)

    def broadcast(scalar):
        v = builder.insert_element(ir.Constant(vty, ir.Undefined), scalar, ir.Constant(i32, 0))
        return builder.shuffle_vector(v, ir.Constant(vty, ir.Undefined), zeros)

    def vptr(data, offset):
        return builder.bitcast(builder.gep(data, [offset]), vty.as_pointer())

    def activation(v):
        """GELU 0.5 v (1 + erf(v / sqrt 2)) with the rational erf above (Horner in u^2)."""
        u = builder.call(vmin, [builder.call(vmax, [builder.fmul(v, splat(SQRT_HALF)), splat(-4.0)]), splat(4.0)])
        u2 = builder.fmul(u, u)
        p = splat(ERF_P[-1])
        for c in reversed(ERF_P[:-1]):
            p = builder.call(fma, [u2, p, splat(c)])
        q = splat(ERF_Q[-1])
        for c in reversed(ERF_Q[:-1]):
            q = builder.call(fma, [u2, q, splat(c)])
        erf = builder.fdiv(builder.fmul(u, p), q)
        return builder.fmul(builder.fmul(v, splat(0.5)), builder.fadd(erf, splat(1.0)))

    def tiles(first, count, width):
        """``count`` tiles of ``width`` vectors from output index ``first``."""
        accs = [cgutils.alloca_once(builder, vty) for _ in range(width)]
        with cgutils.for_range(builder, count) as tile:
            base = builder.add(first, builder.mul(tile.index, const(VEC * width)))
            for k in range(width):
                builder.store(builder.load(vptr(b.data, builder.add(base, const(VEC * k))), align=4), accs[k])
            with cgutils.for_range(builder, n_in) as row:
                xj = broadcast(builder.load(builder.gep(x.data, [row.index])))
                start = builder.add(builder.mul(row.index, n_out), base)
                for k in range(width):
                    wk = builder.load(vptr(w.data, builder.add(start, const(VEC * k))), align=4)
                    builder.store(builder.call(fma, [wk, xj, builder.load(accs[k])]), accs[k])
            for k in range(width):
                v = builder.load(accs[k])
                builder.store(activation(v) if gelu else v, vptr(out.data, builder.add(base, const(VEC * k))), align=4)

    whole = builder.udiv(n_out, const(VEC * TILE))
    tiles(const(0), whole, TILE)
    done = builder.mul(whole, const(VEC * TILE))
    tiles(done, builder.udiv(builder.sub(n_out, done), const(VEC)), 1)  # the rest, one vector a tile
    return context.get_dummy_value()


def _typed(w, b, x, out):
    arrays = (w, b, x, out)
    if not all(isinstance(a, types.Array) and a.dtype == types.float32 and a.layout == "C" for a in arrays):
        raise TypeError(f"dense kernel wants C-contiguous float32 arrays, got {arrays}")
    if (w.ndim, b.ndim, x.ndim, out.ndim) != (2, 1, 1, 1):
        raise TypeError(f"dense kernel wants W (n_in, n_out) and vectors, got {arrays}")
    return types.void(w, b, x, out)


@intrinsic
def dense(typingctx, w, b, x, out):
    """out = W x + b; W (n_in, n_out), n_out % VEC == 0."""
    return _typed(w, b, x, out), lambda c, bu, s, a: _emit(c, bu, s, a, gelu=False)


@intrinsic
def dense_gelu(typingctx, w, b, x, out):
    """out = gelu(W x + b); W (n_in, n_out), n_out % VEC == 0."""
    return _typed(w, b, x, out), lambda c, bu, s, a: _emit(c, bu, s, a, gelu=True)


def padded_width(width: int) -> int:
    """The smallest multiple of VEC at or above ``width`` (extra units carry zero weights)."""
    return -(-width // VEC) * VEC
