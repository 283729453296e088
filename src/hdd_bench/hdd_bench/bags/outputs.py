"""Where a bench writes its bags: refused before anything runs when the folder cannot take them
(a file, a path under a file, a folder it cannot write to, a disk too small for the runs), and
held by one bench at a time.

The size estimate counts what the bag will hold: one MCAP message record per topic per sample
(31 bytes of record header, 16 of message index, and the message's fixed CDR), the snapshot
topics, and a margin for chunk headers, the summary section and metadata.
"""
from __future__ import annotations

import contextlib
import fcntl
import os
import shutil
from pathlib import Path

from hdd_common.params import ConfigError
from hdd_common.wiring import run_topics

RECORD_BYTES = 31 + 16          # MCAP message record header + its message-index entry
MARGIN = 1.05                   # chunk headers and indexes, measured at 2-3 % on the bench's bags
PER_BAG_BYTES = 256 * 1024      # metadata.yaml, configuration, status, summary section
LOCK_NAME = ".hdd-bench.lock"
RESERVE_NAME = ".hdd-bench.reserve"
# kept free while a bench writes, so a disk that fills can still finalize the bag being written,
# the not-run records and summary.json
RESERVE_BYTES = 2 * 1024 * 1024


def check_output_folder(out: Path) -> Path:
    """``out`` as a folder the bench can create and write in, or :class:`ConfigError` naming the path
    and the fix."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: is a file, not a folder; give a folder for the bags (e.g. bags/mine)")
    existing = out
    while not existing.exists():
        if existing.parent == existing:
            break
        existing = existing.parent
    if existing.exists() and not existing.is_dir():
        raise ConfigError(f"--out {out}: {existing} is a file, so no folder can be made under it; give another path")
    probe = existing / f".hdd-bench-write-probe-{os.getpid()}"
    try:
        probe.mkdir()
        probe.rmdir()
    except OSError as exc:
        raise ConfigError(f"--out {out}: cannot write in {existing} ({exc.strerror}); give a folder you can "
                          "write to") from None
    return out


def message_bytes(cfg) -> int:
    """Bytes of bag per simulated sample of a run (every recorded topic)."""
    target = cfg.params["shaker"]["profile.target"]
    per_sample = sum(t.layout.dtype().itemsize + RECORD_BYTES for t in run_topics(target, cfg.specs))
    return per_sample


# the most a compressed bag's sample chunks take of their bytes as written (bench.bag_compression):
# 0.41-0.43 with lz4 and 0.31-0.33 with zstd across the controller sets and shaker profiles, so
# the estimate allows a sixth more and still refuses only what cannot fit
COMPRESSED_SHARE = {"none": 1.0, "lz4": 0.5, "zstd": 0.4}


def sample_bytes(cfg) -> float:
    """Bytes of bag per simulated sample as the run writes them (compressed, if it does)."""
    return message_bytes(cfg) * COMPRESSED_SHARE[cfg.bench["bag_compression"]]


def estimate_bag_bytes(cfg) -> int:
    """The bag a run will write [bytes], with the stated margin."""
    samples = cfg.samples
    size = samples * sample_bytes(cfg)
    for name, spec in cfg.specs.items():
        if spec.snapshots:
            p = cfg.params[name]
            every = max(1, int(round(p.get("snapshot_period_s", 0.01) / cfg.ts)))
            taps = int(p.get("taps", 64))
            size += (samples // every + 1) * (RECORD_BYTES + 80 + 14 * taps)
    return int(size * MARGIN) + PER_BAG_BYTES


def check_disk(out: Path, runs: list) -> None:
    """Refuse runs whose bags would not fit on the disk of ``out`` (``bench.check_disk: false`` skips a
    run's share)."""
    needed = sum(estimate_bag_bytes(cfg) for cfg in runs if cfg.bench["check_disk"])
    if not needed:
        return
    existing = Path(out)
    while not existing.exists():
        existing = existing.parent
    free = shutil.disk_usage(existing).free
    if needed > free:
        mb = 1e-6
        raise ConfigError(f"--out {out}: the bags of {len(runs)} run(s) need about {needed * mb:,.0f} MB "
                          f"({sample_bytes(runs[0]) * 20_000 * mb:.1f} MB per simulated second at 20 kHz, "
                          f"{(MARGIN - 1) * 100:.0f} % margin), and {existing} has {free * mb:,.0f} MB free; shorten "
                          "the runs (bench.duration_s), free space, choose another --out, or set "
                          "bench.bag_compression: lz4 (or zstd), or bench.check_disk: false to run anyway (a full disk then "
                          "stops the run)")


class OutputLock:
    """One bench per output folder: an exclusive lock on ``out/.hdd-bench.lock``, released by the
    kernel when the holder exits however it ends (SIGKILL included)."""

    _held: dict[str, int] = {}      # lock path -> how many holders in this process

    def __init__(self, out: Path):
        self.path = Path(out) / LOCK_NAME
        self.fd = None
        self.nested = False

    def __enter__(self) -> "OutputLock":
        key = str(self.path.resolve())
        if key in OutputLock._held:        # this process holds it already (a campaign around its runs)
            OutputLock._held[key] += 1
            self.nested = True
            return self
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.read(fd, 64).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise ConfigError(f"--out {self.path.parent}: another bench (pid {holder}) is writing there; wait for "
                              "it to finish or choose another --out") from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self.fd = fd
        OutputLock._held[key] = 1
        reserve = self.path.parent / RESERVE_NAME
        try:
            with open(reserve, "wb") as f:
                f.write(b"\0" * RESERVE_BYTES)
                f.flush()
                os.fsync(f.fileno())
        except OSError:
            reserve.unlink(missing_ok=True)      # no room even for that: check_disk says why
        return self

    def __exit__(self, *exc) -> bool:
        key = str(self.path.resolve())
        OutputLock._held[key] -= 1
        if self.nested or OutputLock._held[key]:
            return False
        del OutputLock._held[key]
        (self.path.parent / RESERVE_NAME).unlink(missing_ok=True)
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None
        return False


def release_reserve(folder: Path) -> bool:
    """Give the output folder's reserve back to the disk (it filled); True if there was one."""
    reserve = Path(folder) / RESERVE_NAME
    try:
        reserve.unlink()
        return True
    except OSError:
        return False


@contextlib.contextmanager
def taken_back_if_refused(out: Path):
    """Run a campaign into ``out``; if it ends with an exception (refused, interrupted), remove what
    it made that holds nothing: its lock file, and ``out`` and the parents it created when empty.

    The campaign creates ``out`` and takes its lock before its last checks (the disk's room, the
    nodes' domain), so a refusal would otherwise leave an empty folder behind.  Bags, logs and
    anything that was there before are never touched.
    """
    out = Path(out).absolute()
    made = [f for f in (out, *out.parents) if not f.exists()]     # deepest first
    had_lock = (out / LOCK_NAME).exists()
    try:
        yield
    except BaseException:
        if not had_lock:
            _drop_unheld_lock(out / LOCK_NAME)
        for folder in made:
            _remove_empty_tree(folder)
        raise


def _drop_unheld_lock(path: Path) -> None:
    """Remove the output lock file ``path`` unless a bench holds it (then it is that bench's)."""
    try:
        fd = os.open(path, os.O_RDWR)
    except OSError:
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        path.unlink()
    except OSError:
        pass
    finally:
        os.close(fd)


def _remove_empty_tree(folder: Path) -> None:
    """Remove ``folder`` and the folders under it, each only if it is empty (a file keeps it)."""
    if not folder.is_dir():
        return
    for here, _, _ in os.walk(folder, topdown=False):
        try:
            os.rmdir(here)
        except OSError:
            pass
