"""Sums of products on four-double vectors, in the same order as the scalar loops they replace.

Numba compiles a loop over a matrix's rows or a long dot product to scalar code here: without
fastmath it may not reorder a sum, and the short rows of a plant matrix (18 states) do not pay for
its vector loop's run-time checks.  These steps write the vectors out (LLVM's ``<4 x double>``, one
AVX register) and keep the scalar order of each sum, so the floats are the same as those of the
scalar code, on any machine with IEEE doubles:

- :func:`matvec_lanes` is ``out[i] = 0.0; out[i] += m[i, j] * x[j]`` for ``j`` in order, four
  rows at a time (each row is a lane, so each row's sum is still the scalar one);
- :func:`dot_lanes` is the dot product in four interleaved partial sums (``s_l`` takes the
  elements ``l, l + 4, l + 8, ...``; the tail goes to ``s_0``; then ``(s_0 + s_1) + (s_2 + s_3)``),
  the four sums being one vector's lanes.

They are faster than the scalar loop for the plant's 18-state update and, less so, for the
FxLMS's 323-tap filter of G_out_hat (a single chain of vector adds: more partial sums would be
faster, with other floats); docs/performance.md and CHANGELOG.md give the figures.  Callers use them inside compiled code only.
"""
from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from .jit import njit

LANES = 4

_DOUBLE = ir.DoubleType()
_VECTOR = ir.VectorType(_DOUBLE, LANES)


def lane_blocks(m: np.ndarray) -> np.ndarray:
    """The matrix ``m`` (rows, columns) as :func:`matvec_lanes` reads it: ``blocks[b, j, l] =
    m[4 b + l, j]``, rows past the last padded with zeros (C-contiguous, shape ``(ceil(rows / 4),
    columns, 4)``)."""
    m = np.asarray(m, dtype=float)
    if m.ndim != 2:
        raise ValueError(f"lane_blocks: a matrix, not an array of shape {m.shape}")
    rows, cols = m.shape
    padded = np.zeros((-(-rows // LANES) * LANES, cols))
    padded[:rows] = m
    return np.ascontiguousarray(padded.reshape(-1, LANES, cols).transpose(0, 2, 1))


def _is_c_doubles(t, ndim: int) -> bool:
    return isinstance(t, types.Array) and t.dtype == types.float64 and t.ndim == ndim and t.layout == "C"


def _splat(builder, value):
    one = builder.insert_element(ir.Constant(_VECTOR, ir.Undefined), value, ir.Constant(ir.IntType(32), 0))
    return builder.shuffle_vector(one, ir.Constant(_VECTOR, ir.Undefined),
                                  ir.Constant(ir.VectorType(ir.IntType(32), LANES), [0] * LANES))


def _vector_at(builder, data, index):
    return builder.bitcast(builder.gep(data, [index]), _VECTOR.as_pointer())


@intrinsic
def _matvec_lanes(typingctx, blocks, x, out):
    if not (_is_c_doubles(blocks, 3) and _is_c_doubles(x, 1) and _is_c_doubles(out, 1)):
        return None
    sig = types.void(blocks, x, out)

    def codegen(context, builder, signature, args):
        m = context.make_array(signature.args[0])(context, builder, args[0])
        xa = context.make_array(signature.args[1])(context, builder, args[1])
        oa = context.make_array(signature.args[2])(context, builder, args[2])
        n_blocks, n_cols, _ = cgutils.unpack_tuple(builder, m.shape, 3)
        intp = n_blocks.type
        zero = ir.Constant(_VECTOR, [0.0] * LANES)

        def rows(first, count):
            # ``count`` blocks from ``first`` side by side in the loop over the columns: independent
            # chains of adds, so one block's add latency hides behind the other's
            sums = [cgutils.alloca_once_value(builder, zero) for _ in range(count)]
            blocks_at = [builder.add(first, ir.Constant(intp, c)) for c in range(count)]
            with cgutils.for_range(builder, n_cols) as col:
                xj = _splat(builder, builder.load(builder.gep(xa.data, [col.index])))
                for b, s in zip(blocks_at, sums):
                    at = builder.mul(builder.add(builder.mul(b, n_cols), col.index), ir.Constant(intp, LANES))
                    mj = builder.load(_vector_at(builder, m.data, at), align=8)
                    builder.store(builder.fadd(builder.load(s), builder.fmul(mj, xj)), s)
            for b, s in zip(blocks_at, sums):
                builder.store(builder.load(s), _vector_at(builder, oa.data, builder.mul(b, ir.Constant(intp, LANES))),
                              align=8)

        pairs = builder.udiv(n_blocks, ir.Constant(intp, 2))
        with cgutils.for_range(builder, pairs) as pair:
            rows(builder.mul(pair.index, ir.Constant(intp, 2)), 2)
        odd = builder.icmp_unsigned("!=", builder.urem(n_blocks, ir.Constant(intp, 2)), ir.Constant(intp, 0))
        with builder.if_then(odd):
            rows(builder.sub(n_blocks, ir.Constant(intp, 1)), 1)
        return context.get_dummy_value()
    return sig, codegen


@njit
def matvec_lanes(blocks, x, out) -> None:
    """``out[:4 nb] = M @ x`` for ``blocks = lane_blocks(M)`` (shape ``(nb, columns, 4)``), each
    row summed over the columns in order from 0.0; ``out`` takes the padding rows too."""
    if x.size != blocks.shape[1] or out.size < blocks.shape[0] * LANES:
        raise ValueError("matvec_lanes: x must have one value per column and out one per padded row")
    _matvec_lanes(blocks, x, out)


@intrinsic
def _dot_lanes(typingctx, a, b):
    if not (_is_c_doubles(a, 1) and _is_c_doubles(b, 1)):
        return None
    sig = types.float64(a, b)

    def codegen(context, builder, signature, args):
        aa = context.make_array(signature.args[0])(context, builder, args[0])
        ba = context.make_array(signature.args[1])(context, builder, args[1])
        n = builder.extract_value(aa.shape, 0)
        intp = n.type
        four = ir.Constant(intp, LANES)
        acc = cgutils.alloca_once_value(builder, ir.Constant(_VECTOR, [0.0] * LANES))
        with cgutils.for_range(builder, builder.udiv(n, four)) as step:
            at = builder.mul(step.index, four)
            av = builder.load(_vector_at(builder, aa.data, at), align=8)
            bv = builder.load(_vector_at(builder, ba.data, at), align=8)
            builder.store(builder.fadd(builder.load(acc), builder.fmul(av, bv)), acc)
        total = builder.load(acc)
        s0 = cgutils.alloca_once_value(builder, builder.extract_element(total, ir.Constant(ir.IntType(32), 0)))
        with cgutils.for_range(builder, n, start=builder.mul(builder.udiv(n, four), four)) as tail:
            i = tail.index
            prod = builder.fmul(builder.load(builder.gep(aa.data, [i])), builder.load(builder.gep(ba.data, [i])))
            builder.store(builder.fadd(builder.load(s0), prod), s0)
        lane = [builder.extract_element(total, ir.Constant(ir.IntType(32), j)) for j in range(1, LANES)]
        return builder.fadd(builder.fadd(builder.load(s0), lane[0]), builder.fadd(lane[1], lane[2]))
    return sig, codegen


@njit
def dot_lanes(a, b) -> float:
    """``sum(a * b)`` in four interleaved partial sums, the lanes of one vector (see the module
    docstring for the order); ``a`` and ``b`` C-contiguous, of one size."""
    if a.size != b.size:
        raise ValueError("dot_lanes: the two arrays must have the same size")
    return _dot_lanes(a, b)
