"""Process-wide defaults the bench's entry points set before anything else is imported: the ROS
graph kept on loopback (no rclpy import here: it must run before any rclpy context exists),
one BLAS thread (it must run before numpy is imported), a Ctrl-C during a node program's
imports without a traceback, and a node program's stacks on request (SIGUSR1)."""
import os


def localhost_env() -> None:
    """Default ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless the user set a range."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def single_thread_blas() -> None:
    """Default ``OPENBLAS_NUM_THREADS=1`` (the BLAS of the numpy and scipy wheels) unless the
    user set it; child processes (nodes, workers, benchmark children) inherit it.

    The bench's matrices are tiny (a plant of a few states, a fit of three columns): a BLAS
    thread pool gains nothing on them, and its threads keep spinning after each call, on the
    cores the fused loop and the bag recorder need (a direct run took three times as long with the
    pool on a loaded 2-core machine).  Has no effect once numpy is loaded.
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


def quiet_interrupt() -> None:
    """Let a Ctrl-C that nothing catches end the process without a traceback.

    Python still ends the process by SIGINT after the hook (status 130 in a shell, as for a
    Ctrl-C before Python handles signals at all); only the traceback goes.  Other exceptions,
    and every exception in an interactive session, are shown as before.  Calling it again
    changes nothing.
    """
    import sys
    show = sys.excepthook
    if getattr(show, "quiet_interrupt", False):
        return

    def hook(kind, value, tb):
        if issubclass(kind, KeyboardInterrupt) and not (sys.flags.interactive or hasattr(sys, "ps1")):
            return
        show(kind, value, tb)
    hook.quiet_interrupt = True
    sys.excepthook = hook


class HeldInterrupt:
    """A Ctrl-C (SIGINT) held from creation to :meth:`release`, then given to the handler that
    was in place (see :func:`hold_interrupt`)."""

    def __init__(self):
        import signal
        import threading
        self.arrived = False
        self.previous = None
        # signal.signal works in the main thread only, and would replace rclpy's own handler (a
        # process that imports a node module after rclpy.init installed it: Ctrl-C is rclpy's
        # then); an ignored Ctrl-C stays ignored
        if (threading.current_thread() is threading.main_thread() and not rclpy_handles_signals()
                and signal.getsignal(signal.SIGINT) != signal.SIG_IGN):
            self.previous = signal.signal(signal.SIGINT, self._hold)

    def _hold(self, signum, frame):
        if self.arrived:                # a second Ctrl-C: the user insists, raise it where it lands
            raise KeyboardInterrupt
        self.arrived = True

    def release(self, deliver: bool = True) -> bool:
        """Put the previous handler back; with ``deliver``, act on a held Ctrl-C as it would have
        (``KeyboardInterrupt`` raised here, for Python's default).  Returns whether one came."""
        import os
        import signal
        if self.previous is None:
            return False
        previous, self.previous = self.previous, None
        signal.signal(signal.SIGINT, previous)
        if self.arrived and deliver:
            if callable(previous):
                previous(signal.SIGINT, None)
            elif previous == signal.SIG_DFL:
                os.kill(os.getpid(), signal.SIGINT)
        return self.arrived


def rclpy_handles_signals() -> bool:
    """Whether rclpy's signal handlers are installed (read from rclpy if it is loaded, never by
    loading it)."""
    import sys
    signals = sys.modules.get("rclpy.signals")
    return signals is not None and signals.get_current_signal_handlers_options() != signals.SignalHandlerOptions.NO


def stacks_on_request() -> bool:
    """Have SIGUSR1 write every Python thread's stack to stderr (a node process's log), where
    nothing else handles SIGUSR1 yet; returns whether it does now.

    A node program calls it first, before its imports: a node that never answers (stuck in an
    import, in rclpy's start or in its middleware) shows where when the bench asks
    (:meth:`hdd_bench.run.graph.processes.NodeProcesses.stacks`), and the process goes on.
    ``faulthandler`` writes from its signal handler, so a thread blocked in C code answers too.
    """
    import faulthandler
    import signal
    if signal.getsignal(signal.SIGUSR1) not in (signal.SIG_DFL, None):      # a program's own handler
        return False
    try:
        faulthandler.register(signal.SIGUSR1, all_threads=True)
    except (ValueError, RuntimeError, OSError):     # no usable stderr (a closed one)
        return False
    return True


def hold_interrupt() -> HeldInterrupt:
    """Hold Ctrl-C while a program's modules import, and raise it once they have.

    A node program gets Ctrl-C as ``KeyboardInterrupt`` wherever it lands, and while numpy,
    scipy, numba and rclpy import (seconds on a loaded machine) it lands inside them: in a C
    extension's initialisation, which turns it into an ImportError, one that an optional import
    may swallow (the program then runs on as if no Ctrl-C came) or that ends the program with a
    traceback naming a missing library.  Held, it is raised after the imports, where Python code
    of the program's own sees it; a second Ctrl-C is raised at once.  Imported as a library (the
    bench imports the node modules), a module that holds it only delays a Ctrl-C by its imports.
    Also :func:`quiet_interrupt`, for the held one is raised where no ``main`` catches it yet.
    """
    quiet_interrupt()
    return HeldInterrupt()
