"""What the machine gives a measurement, probed beside it: the disk's write rate (one writer or
several, synced or not) and its counters, what two CPU-bound or memory-bound processes get
against one, and the CPU time the hypervisor takes (steal).

The benchmark sets its runs beside these: a run's ceiling is the disk or the machine, not a
number from another day.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

# ---- the disk ----

def _disk_probe_block():
    import numpy as np
    return np.random.default_rng(0).integers(0, 255, 1 << 23, dtype=np.uint8)   # 8 MB


def write_disk_probe(path: Path, megabytes: float, block=None, synced: bool = True) -> int:
    """Write about ``megabytes`` to a new file ``path`` in the bag's chunk size the way a bag is
    written (:mod:`hdd_bench.bags.uncached`: past the page cache where the filesystem allows), sync
    it (unless not ``synced``: a bag is not) and remove it; returns the bytes written."""
    from hdd_bench.bags import reopen_uncached
    block = _disk_probe_block() if block is None else block
    f = reopen_uncached(open(path, "wb"))
    try:
        for _ in range(max(1, int(megabytes / 8.4))):
            f.write(memoryview(block))
    finally:
        f.close()
    if synced:
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    size = path.stat().st_size
    path.unlink()
    return size


def measure_disk(folder: Path, megabytes: float, repeats: int = 1) -> float:
    """MB/s of plain sequential writes of ``megabytes`` to a new file in ``folder`` (the most any
    recording to that disk can sustain), written and synced by :func:`write_disk_probe` (the
    median of ``repeats``)."""
    import statistics
    block = _disk_probe_block()
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        size = write_disk_probe(Path(folder) / "disk-probe", megabytes, block)
        rates.append(size / 1e6 / (time.perf_counter() - t0))
    return statistics.median(rates)


def measure_disk_writers(folder: Path, megabytes: float, writers: int, synced: bool = True) -> float:
    """MB/s all together of ``writers`` threads each writing ``megabytes`` to a file of its own in
    ``folder`` by :func:`write_disk_probe` (a population's workers write their bags at once),
    each synced at its end unless not ``synced``."""
    from concurrent.futures import ThreadPoolExecutor
    block = _disk_probe_block()
    t0 = time.perf_counter()
    with ThreadPoolExecutor(writers) as pool:
        sizes = list(pool.map(lambda i: write_disk_probe(Path(folder) / f"disk-probe-{i}", megabytes, block, synced),
                              range(writers)))
    return sum(sizes) / 1e6 / (time.perf_counter() - t0)


def disk_counters(folder: Path) -> tuple[int, int, int] | None:
    """(bytes read, bytes written, ms busy) so far of the block device that holds ``folder``, from
    Linux's /proc/diskstats (sectors of 512 bytes; "time spent doing I/Os"), or None where there
    is no such device (another system, a filesystem with no block device of its own)."""
    try:
        dev = os.stat(folder).st_dev
        with open("/proc/diskstats") as f:
            for line in f:
                v = line.split()
                if len(v) > 12 and (int(v[0]), int(v[1])) == (os.major(dev), os.minor(dev)):
                    return int(v[5]) * 512, int(v[9]) * 512, int(v[12])
    except (OSError, ValueError):
        pass
    return None


def folder_megabytes(folder: Path) -> float:
    """The size of the files under ``folder`` [MB], 0 where there is no such folder (what a run
    wrote there, against the device's own counters, :func:`disk_traffic`)."""
    return sum(f.stat().st_size for f in Path(folder).rglob("*") if f.is_file()) / 1e6


def disk_traffic(before, after, wall_s: float) -> dict:
    """What the device did between two :func:`disk_counters`: MB read and written (every process
    on the machine, and the filesystem's journal, besides the runs) and the share of the wall
    time it had I/O in flight (``busy_fraction``; 1 is a device that never waited for work)."""
    if before is None or after is None or wall_s <= 0:
        return {}
    return {"disk_read_mb": (after[0] - before[0]) / 1e6, "disk_written_mb": (after[1] - before[1]) / 1e6,
            "disk_busy_fraction": (after[2] - before[2]) / 1e3 / wall_s}


# ---- the CPU: the hypervisor's share, two processes against one ----

def cpu_steal() -> tuple[int, int] | None:
    """(steal, total) CPU time of the whole machine so far, in clock ticks (Linux's /proc/stat):
    the time the hypervisor ran something else while this machine's CPUs wanted to run."""
    try:
        with open("/proc/stat") as f:
            fields = [int(v) for v in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    return (fields[7] if len(fields) > 7 else 0), sum(fields[:8])


def steal_fraction(before, after) -> float | None:
    """The share of the machine's CPU time the hypervisor took between two :func:`cpu_steal`."""
    if before is None or after is None or after[1] <= before[1]:
        return None
    return (after[0] - before[0]) / (after[1] - before[1])


CPU_LOOP = "import time; t = time.perf_counter(); x = 0\nfor i in range({n}): x += i\nprint(time.perf_counter() - t)"


# a run's memory traffic without the run: 15 MB (a 1 s bag) copied over and over, with a write
# every 4 kB so no copy is of an unchanged page
MEMORY_LOOP = ("import time, numpy as np; a = np.ones(15_000_000 // 8); b = np.empty_like(a)\n"
               "t = time.perf_counter()\nfor _ in range({n}): np.copyto(b, a); a[::512] += 1.0\n"
               "print(time.perf_counter() - t)")


def measure_parallel_cpu(iterations: int = 10_000_000, code: str | None = None) -> dict:
    """What two CPU-bound processes get on this machine against one: the same pure-Python loop
    (or ``code``, which prints its own seconds) in one process, then in two at once
    (``speedup`` = 2 x one's time / the slower of the two).  On an idle machine with two cores
    it is 2; a shared or oversubscribed host (steal time) gives less, and no population of two
    workers can scale past it."""
    code = code or CPU_LOOP.format(n=iterations)

    def run(k: int) -> float:
        procs = [subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True) for _ in range(k)]
        return max(float(p.communicate(timeout=600)[0]) for p in procs)
    one = run(1)
    st0 = cpu_steal()
    two = run(2)
    return {"one_s": one, "two_s": two, "speedup": 2 * one / two, "steal_fraction": steal_fraction(st0, cpu_steal())}


def measure_parallel_memory(copies: int = 300) -> dict:
    """:func:`measure_parallel_cpu` for memory-bound processes: each copies 15 MB, a 1 s run's
    bag, ``copies`` times.  Two such processes share the caches and the memory bus, which a
    pure-Python loop does not use, and a population's runs do."""
    return measure_parallel_cpu(code=MEMORY_LOOP.format(n=copies))
