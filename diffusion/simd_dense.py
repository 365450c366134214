"""A register-blocked dense layer (optionally with GELU fused), as explicit SIMD inside numba.

out = act(W x + b), W stored transposed (n_in, n_out) and C-contiguous, n_out a multiple of ``VEC``.

Why explicit vectors: numba's loop vectoriser follows LLVM's preference for 256-bit registers on
these Xeons and reloads and stores ``out`` on every pass over the inputs. Here a tile of
``TILE`` x ``VEC`` outputs (256 floats with AVX-512) lives in registers for the whole pass:

    for each output tile:   acc[0..TILE) = b[tile]                      (TILE vector registers)
        for j in 0..n_in:   acc[k] = fma(W[j, tile_k], broadcast(x[j]), acc[k])
        out[tile] = act(acc)

so the weights stream through once, one fused multiply-add per 16 weights, and nothing else touches
memory. It took the 60-step sampler from 1.9 to 0.9-1.1 ms per action (``bench sampler``).
Batch 1 is bound by streaming the weights from L2; ``dense_gelu_batch`` feeds each loaded weight
vector to up to 8 robots' accumulators, which halves the cost per robot at an evaluation cell's 10.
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
# Robots per pass of the batched kernel, largest first: each weight vector feeds a group's
# accumulators (TILE / size vectors per robot), so B robots read the weights ~B / 8 times, not B.
GROUPS = (8, 4, 2, 1)
ALIGN = 64


def aligned(array: np.ndarray, align: int = ALIGN) -> np.ndarray:
    """A C-contiguous float32 copy of ``array`` whose data starts on an ``align``-byte boundary."""
    array = np.asarray(array, dtype=np.float32)
    buffer = np.empty(array.nbytes + align, dtype=np.uint8)
    start = (-buffer.ctypes.data) % align
    out = buffer[start : start + array.nbytes].view(np.float32).reshape(array.shape)
    out[...] = array
    return out


class _Emitter:
    """LLVM IR for out_r = act(W x_r + b) over a group of robots r that share each weight load."""

    def __init__(self, context, builder, gelu: bool):
        self.builder, self.gelu = builder, gelu
        self.f32, self.i32 = ir.FloatType(), ir.IntType(32)
        self.vty = ir.VectorType(self.f32, VEC)
        self.intp = context.get_value_type(types.intp)
        vfunc = lambda name, n: cgutils.get_or_insert_function(  # noqa: E731
            builder.module, ir.FunctionType(self.vty, [self.vty] * n), f"llvm.{name}.v{VEC}f32"
        )
        self.fma, self.vmin, self.vmax = vfunc("fma", 3), vfunc("minnum", 2), vfunc("maxnum", 2)

    def const(self, value):
        return ir.Constant(self.intp, value)

    def splat(self, value):
        return ir.Constant(self.vty, [ir.Constant(self.f32, float(value))] * VEC)

    def broadcast(self, scalar):
        bu, undef = self.builder, ir.Constant(self.vty, ir.Undefined)
        v = bu.insert_element(undef, scalar, ir.Constant(self.i32, 0))
        return bu.shuffle_vector(v, undef, ir.Constant(ir.VectorType(self.i32, VEC), [0] * VEC))

    def vptr(self, data, offset):
        return self.builder.bitcast(self.builder.gep(data, [offset]), self.vty.as_pointer())

    def activation(self, v):
        """GELU 0.5 v (1 + erf(v / sqrt 2)) with the rational erf above (Horner in u^2)."""
        bu, splat = self.builder, self.splat
        u = bu.call(self.vmin, [bu.call(self.vmax, [bu.fmul(v, splat(SQRT_HALF)), splat(-4.0)]), splat(4.0)])
        u2 = bu.fmul(u, u)
        p = splat(ERF_P[-1])
        for c in reversed(ERF_P[:-1]):
            p = bu.call(self.fma, [u2, p, splat(c)])
        q = splat(ERF_Q[-1])
        for c in reversed(ERF_Q[:-1]):
            q = bu.call(self.fma, [u2, q, splat(c)])
        erf = bu.fdiv(bu.fmul(u, p), q)
        return bu.fmul(bu.fmul(v, splat(0.5)), bu.fadd(erf, splat(1.0)))

    def tiles(self, w, n_in, n_out, b, robots, first, count, width):
        """``count`` tiles of ``width`` vectors from output ``first``; robots: [(x_ptr, out_ptr)]."""
        bu, const = self.builder, self.const
        accs = [[cgutils.alloca_once(bu, self.vty) for _ in range(width)] for _ in robots]
        with cgutils.for_range(bu, count) as tile:
            base = bu.add(first, bu.mul(tile.index, const(VEC * width)))
            for k in range(width):
                bias = bu.load(self.vptr(b, bu.add(base, const(VEC * k))), align=4)
                for acc in accs:
                    bu.store(bias, acc[k])
            with cgutils.for_range(bu, n_in) as row:
                xs = [self.broadcast(bu.load(bu.gep(x, [row.index]))) for x, _ in robots]
                start = bu.add(bu.mul(row.index, n_out), base)
                for k in range(width):
                    wk = bu.load(self.vptr(w, bu.add(start, const(VEC * k))), align=4)
                    for xj, acc in zip(xs, accs, strict=True):
                        bu.store(bu.call(self.fma, [wk, xj, bu.load(acc[k])]), acc[k])
            for (_, out), acc in zip(robots, accs, strict=True):
                for k in range(width):
                    v = bu.load(acc[k])
                    v = self.activation(v) if self.gelu else v
                    bu.store(v, self.vptr(out, bu.add(base, const(VEC * k))), align=4)

    def layer(self, w, n_in, n_out, b, robots):
        """Whole tiles of TILE / len(robots) vectors per robot, then the rest one vector a tile."""
        bu, const = self.builder, self.const
        width = max(TILE // len(robots), 1)
        whole = bu.udiv(n_out, const(VEC * width))
        self.tiles(w, n_in, n_out, b, robots, const(0), whole, width)
        done = bu.mul(whole, const(VEC * width))
        self.tiles(w, n_in, n_out, b, robots, done, bu.udiv(bu.sub(n_out, done), const(VEC)), 1)


def _arrays(context, builder, signature, args):
    return [context.make_array(t)(context, builder, a) for t, a in zip(signature.args, args, strict=True)]


def _emit_one(context, builder, signature, args, gelu: bool):
    w, b, x, out = _arrays(context, builder, signature, args)
    n_in, n_out = cgutils.unpack_tuple(builder, w.shape, 2)
    _Emitter(context, builder, gelu).layer(w.data, n_in, n_out, b.data, [(x.data, out.data)])
    return context.get_dummy_value()


def _emit_batch(context, builder, signature, args, gelu: bool):
    """Robots in groups of GROUPS sizes, each weight vector loaded once per group."""
    w, b, x, out = _arrays(context, builder, signature, args)
    n_in, n_out = cgutils.unpack_tuple(builder, w.shape, 2)
    batch, x_stride = cgutils.unpack_tuple(builder, x.shape, 2)
    out_stride = cgutils.unpack_tuple(builder, out.shape, 2)[1]
    em, bu = _Emitter(context, builder, gelu), builder

    def robot(index):
        return bu.gep(x.data, [bu.mul(index, x_stride)]), bu.gep(out.data, [bu.mul(index, out_stride)])

    done = em.const(0)
    for size in GROUPS:  # as many groups of each size as fit, largest first
        count = bu.udiv(bu.sub(batch, done), em.const(size))
        with cgutils.for_range(bu, count) as group:
            first = bu.add(done, bu.mul(group.index, em.const(size)))
            em.layer(w.data, n_in, n_out, b.data, [robot(bu.add(first, em.const(r))) for r in range(size)])
        done = bu.add(done, bu.mul(count, em.const(size)))
    return context.get_dummy_value()


def _typed(w, b, x, out, batch: bool):
    arrays = (w, b, x, out)
    if not all(isinstance(a, types.Array) and a.dtype == types.float32 and a.layout == "C" for a in arrays):
        raise TypeError(f"dense kernel wants C-contiguous float32 arrays, got {arrays}")
    want = (2, 1, 2, 2) if batch else (2, 1, 1, 1)
    if (w.ndim, b.ndim, x.ndim, out.ndim) != want:
        raise TypeError(f"dense kernel wants arrays of {want} dimensions (W, b, x, out), got {arrays}")
    return types.void(w, b, x, out)


@intrinsic
def dense(typingctx, w, b, x, out):
    """out = W x + b; W (n_in, n_out), n_out % VEC == 0."""
    return _typed(w, b, x, out, False), lambda c, bu, s, a: _emit_one(c, bu, s, a, gelu=False)


@intrinsic
def dense_gelu(typingctx, w, b, x, out):
    """out = gelu(W x + b); W (n_in, n_out), n_out % VEC == 0."""
    return _typed(w, b, x, out, False), lambda c, bu, s, a: _emit_one(c, bu, s, a, gelu=True)


@intrinsic
def dense_gelu_batch(typingctx, w, b, x, out):
    """out[r] = gelu(W x[r] + b) for every robot r; x (B, n_in), out (B, n_out), n_out % VEC == 0."""
    return _typed(w, b, x, out, True), lambda c, bu, s, a: _emit_batch(c, bu, s, a, gelu=True)


def padded_width(width: int) -> int:
    """The smallest multiple of VEC at or above ``width`` (extra units carry zero weights)."""
    return -(-width // VEC) * VEC
