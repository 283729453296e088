"""The compiler every core's step goes through: numba's ``njit``, with an on-disk cache that
cannot go stale.

Numba keys a cached function on its own source file only: change :func:`hdd_plant.drive.plant_update`
and the fused loop of :mod:`hdd_bench.run.direct`, which inlines it, would load its old machine code.
So the cache lives in a folder named after a hash of every module that holds a compiled step
(:data:`KERNEL_MODULES`) and of the numba version; editing any of them starts a fresh folder.
The folder is under the Python environment (``<sys.prefix>/var/cache/hdd-bench-numba``), or
``$HDD_BENCH_JIT_CACHE`` when set.
"""
from __future__ import annotations

import functools
import hashlib
import importlib.util
import os
import sys
from pathlib import Path

import numba
from numba import carray, errors, types
from numba import njit as _njit
from numba.core import cgutils
from numba.extending import intrinsic, overload

# every module with an @njit function (a test checks the list against the sources)
# (hdd_bench.run.fused writes the direct mode's loop; a plugin's own compiled steps are hashed into the
# name of the loop that inlines them)
KERNEL_MODULES = ("hdd_common.jit", "hdd_common.lanes", "hdd_common.sos",
                  "hdd_plant.electronics", "hdd_plant.drive", "hdd_plant.accelerometer",
                  "hdd_controllers.iir", "hdd_controllers.lead_lag", "hdd_controllers.fxlms",
                  "hdd_controllers.dob", "hdd_controllers.plugins", "hdd_bench.run.fused", "hdd_bench.bags.mcap_bulk")


@functools.lru_cache(maxsize=1)
def _source_hash() -> str:
    h = hashlib.sha256(numba.__version__.encode())
    for name in KERNEL_MODULES:
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.origin:
            h.update(Path(spec.origin).read_bytes())
    return h.hexdigest()[:16]


def cache_dir() -> Path:
    root = os.environ.get("HDD_BENCH_JIT_CACHE") or os.path.join(sys.prefix, "var", "cache", "hdd-bench-numba")
    return Path(root) / _source_hash()


def _configure() -> None:
    # numba creates the folder when it first saves there (and falls back to its own locations
    # when it cannot)
    numba.config.CACHE_DIR = str(cache_dir())


_configure()


def precompile(fn, *args):
    """Compile ``fn`` (or load it from the cache) for the types of ``args``, without running it,
    and return that compiled specialization: a node does this on *configure*, so its first sample
    does not wait for the compiler.

    A core's Python ``step`` calls the specialization once it has it.  Called from Python, the
    dispatcher (``fn`` itself) resolves the type of every argument on every call, and for a step
    whose state is a tuple of arrays that costs more than the step (docs/performance.md gives the
    figures).  The specialization
    converts each argument to the type it was compiled for and checks no array's dtype or shape,
    so a core passes it only arguments built as ``args`` were: its own kernel, which it builds
    the same way every time, and numbers.
    """
    signature = tuple(numba.typeof(a) for a in args)
    fn.compile(signature)
    return fn.get_overload(signature)


def njit(fn):
    """Compile ``fn`` in nopython mode, cached (see the module docstring); no fastmath, so the
    floats are the same in every mode and on every run.  Compiled code releases the interpreter
    lock, so the direct mode records one block while it simulates the next.

    Steps are inlined into the compiled functions that call them (the fused loop, a step that
    uses another): a call between compiled functions would count references to every array it
    passes, which costs more than a small filter's arithmetic.
    """
    return _njit(cache=True, nogil=True, inline="always")(fn)


def njit_loop(fn):
    """Compile a loop that calls the steps (the direct mode's fused loop): like :func:`njit`, but
    not inlined itself, since Python calls it."""
    return _njit(cache=True, nogil=True)(fn)


@intrinsic
def _address_as_pointer(typingctx, address):
    sig = types.voidptr(address)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], cgutils.voidptr_t)
    return sig, codegen


def borrow(value):
    """Inside compiled code: ``value`` with every array in it (nested tuples too) replaced by a
    view that does no reference counting.

    Numba counts references to each array a compiled step takes from its state tuple, with an
    atomic operation per array per call; in a loop of small steps that costs more than their
    arithmetic.  A loop that borrows the states once up front runs
    without it.  The views are valid while the caller holds the arrays (for the whole call).
    """
    raise TypeError("borrow is only available inside compiled code")


@overload(borrow)
def _borrow(value):
    if isinstance(value, types.Array):
        if value.layout != "C":
            raise errors.TypingError(f"borrow: a core's state array must be C-contiguous, not {value}")
        return lambda value: carray(_address_as_pointer(value.ctypes.data), value.shape, value.dtype)
    if isinstance(value, types.BaseNamedTuple):
        # a kernel with named fields keeps them: the steps read ``plant.z``, not ``plant[2]``
        items = "".join(f"borrow(value[{i}]), " for i in range(len(value)))
        scope = {"borrow": borrow, "kind": value.instance_class}
        exec(f"def impl(value):\n    return kind({items})\n", scope)
        return scope["impl"]
    if isinstance(value, types.BaseTuple):
        items = "".join(f"borrow(value[{i}]), " for i in range(len(value)))
        scope = {"borrow": borrow}
        exec(f"def impl(value):\n    return ({items})\n", scope)
        return scope["impl"]
    return lambda value: value


def store_unaligned(buf, offset, value):
    """Inside compiled code: write ``value`` (a scalar) into the uint8 array ``buf`` as its
    ``value.itemsize`` bytes from byte ``offset`` on, in one store whatever the alignment.

    The bytes are the machine's own order; the bench writes little-endian CDR and MCAP, so the
    callers check for a little-endian machine.  No bounds check: the caller guarantees
    ``offset + itemsize <= buf.size``.  (A byte-by-byte copy costs one store per byte, and
    numba's negative-index handling on every index.)
    """
    raise TypeError("store_unaligned is only available inside compiled code")


@intrinsic
def _store_unaligned(typingctx, buf, offset, value):
    if not (isinstance(buf, types.Array) and buf.dtype == types.uint8 and buf.layout == "C"
            and isinstance(offset, types.Integer) and isinstance(value, (types.Integer, types.Float))):
        return None
    sig = types.void(buf, offset, value)

    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        ptr = builder.gep(ary.data, [args[1]])
        target = builder.bitcast(ptr, context.get_value_type(signature.args[2]).as_pointer())
        builder.store(args[2], target, align=1)
        return context.get_dummy_value()
    return sig, codegen


@overload(store_unaligned)
def _store_unaligned_impl(buf, offset, value):
    return lambda buf, offset, value: _store_unaligned(buf, offset, value)

