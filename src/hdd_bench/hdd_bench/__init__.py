from hdd_common.env import keep_freed_memory, single_thread_blas

__version__ = "0.1.0"

# One OpenBLAS thread for every process that imports the bench (a user's own setting wins),
# before numpy is loaded: see single_thread_blas.  With the pool, a population's serial runs and
# its designs also took twice the CPU time that Dask's workers (one thread each) took.
single_thread_blas()
# Freed blocks and bags' buffers kept for the next ones instead of faulted in anew: see
# keep_freed_memory (a Dask worker's task thread gave its memory back to the kernel at once).
keep_freed_memory()
