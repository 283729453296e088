"""Process-wide defaults the bench's entry points set before anything else is imported: the ROS
graph kept on loopback (no rclpy import here: it must run before any rclpy context exists), and
one BLAS thread (it must run before numpy is imported)."""
import os


def localhost_env() -> None:
    """Default ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless the user set a range."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def single_thread_blas() -> None:
    """Default ``OPENBLAS_NUM_THREADS=1`` (the BLAS of the numpy and scipy wheels) unless the
    user set it; child processes (nodes, workers, benchmark children) inherit it.

    The bench's matrices are tiny (a plant of a few states, a fit of three columns): a BLAS
    thread pool gains nothing on them, and its threads keep spinning after each call, on the
    cores the fused loop and the bag recorder need.  Measured on a loaded 2-core machine: the
    direct mode's setup (the plant's ``expm``) 2-3 ms with one thread against 45-50 ms with
    the pool, and a 10 s direct run 0.21 s against 0.65 s.  Has no effect once numpy is loaded.
    """
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


# glibc's mallopt parameters (malloc.h)
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3


def keep_freed_memory(trim_bytes: int = 256 << 20, mmap_bytes: int = 32 << 20) -> bool:
    """Have glibc's malloc keep memory a process freed for its next allocations, rather than
    hand it back to the kernel: allocations up to ``mmap_bytes`` come from the heap, and a heap
    is trimmed only past ``trim_bytes`` free at its top.  Returns whether it was set (glibc only).

    The bench allocates and frees arrays of megabytes per block and per bag.  By default glibc
    maps the largest of them anew each time and, in a thread other than the main one (a Dask
    worker runs its tasks on one), gives freed heap back at once; every page of new memory is a
    fault, and on a virtual machine whose host takes freed guest memory back (virtio-balloon
    free page reporting) a fault on the host.  Measured on a population worker: 45 000 page
    faults for 16 bags read back without this, 1 000 with it; two workers' runs serialized on
    those faults.  Unlike ``MALLOC_ARENA_MAX``-style variables it works after the process started.
    """
    import ctypes
    import ctypes.util
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, mmap_bytes)) and bool(mallopt(_M_TRIM_THRESHOLD, trim_bytes))
