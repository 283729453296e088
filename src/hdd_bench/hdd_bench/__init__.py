import os

__version__ = "0.1.0"

# One OpenBLAS thread, set before numpy loads it (a user's own setting wins).  The bench's
# matrices are small (an 18-state plant, its designs' fits): OpenBLAS's extra threads saved
# nothing there and spun on the cores the runs need.  With them, a population's serial runs and
# its designs took twice the CPU time that Dask's workers (which get one thread from Dask) took
# for the same runs, and designing a 64-run population took 4-8 s instead of 1-3 s.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
