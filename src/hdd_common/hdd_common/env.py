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
