"""Each bench gets a ROS domain of its own, on loopback.

A bench claims a domain id with an exclusive lock file, so two benches on one machine
never share a graph; child processes inherit the environment.  An explicit
``ROS_DOMAIN_ID`` is honoured but still claimed, so a clash is refused rather than
silently mixing two campaigns' topics.
"""
from __future__ import annotations

import fcntl
import os
import random
import tempfile
from pathlib import Path

LOCK_DIR = Path(tempfile.gettempdir()) / "hdd_bench_domains"
# ids 1-101 keep Fast DDS's ports in the usual range; 0 is left to everything else
CANDIDATES = range(1, 102)


class DomainError(RuntimeError):
    pass


_held: dict[int, int] = {}


def _try_lock(domain: int) -> int | None:
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    fd = os.open(LOCK_DIR / f"{domain}.lock", os.O_CREAT | os.O_RDWR, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())
    return fd


def claim_domain(requested: int | None = None) -> int:
    """Claim ``requested`` (or ``$ROS_DOMAIN_ID``, or a free id) and export it; returns the id."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if requested is None and os.environ.get("ROS_DOMAIN_ID", "").strip():
        requested = int(os.environ["ROS_DOMAIN_ID"])
    if requested is not None:
        if requested in _held:
            return requested
        fd = _try_lock(requested)
        if fd is None:
            raise DomainError(f"ROS domain {requested} is in use by another bench on this machine; "
                              f"unset ROS_DOMAIN_ID (a free domain is then chosen) or pick another")
        _held[requested] = fd
        os.environ["ROS_DOMAIN_ID"] = str(requested)
        return requested
    order = list(CANDIDATES)
    random.Random(os.getpid()).shuffle(order)
    for d in order:
        fd = _try_lock(d)
        if fd is not None:
            _held[d] = fd
            os.environ["ROS_DOMAIN_ID"] = str(d)
            return d
    raise DomainError("no free ROS domain id among 1-101 on this machine")


def release_domain(domain: int) -> None:
    fd = _held.pop(domain, None)
    if fd is not None:
        os.close(fd)


def install_stop_signals() -> None:
    """SIGTERM and SIGINT both stop a bench the way Ctrl-C does (bags finalized, nodes ended).

    SIGINT is set explicitly: a shell without job control starts background commands with
    it ignored, and Python keeps that, so ``kill -INT`` would otherwise do nothing.
    """
    import signal

    def _stop(signum, frame):
        raise KeyboardInterrupt
    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, signal.default_int_handler)
