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

from hdd_common.env import localhost_env

LOCK_DIR = Path(tempfile.gettempdir()) / "hdd_bench_domains"
# ids 1-101 keep Fast DDS's ports in the usual range; 0 is left to everything else
CANDIDATES = range(1, 102)


class DomainError(RuntimeError):
    pass


_held: dict[str, int] = {}      # lock name -> fd
_claims: list[tuple[int, list[str]]] = []     # (domain, its lock names), in the order claimed


def _try_lock(name: str) -> int | None:
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    fd = os.open(LOCK_DIR / f"{name}.lock", os.O_CREAT | os.O_RDWR, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())
    return fd


def _hold(names: list[str]) -> bool:
    """Take every lock of ``names`` or none (a lock this process holds already is refused too: two
    benches in one process must not share a graph either)."""
    fds = []
    for name in names:
        fd = _try_lock(name)
        if fd is None:
            for _, f in fds:
                os.close(f)
            return False
        fds.append((name, fd))
    _held.update(dict(fds))
    return True


def domain_from_env() -> int | None:
    """``$ROS_DOMAIN_ID`` as a number (None when unset or empty); a DomainError if it is no number."""
    value = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if not value:
        return None
    if not value.isdigit():
        raise DomainError(f"ROS_DOMAIN_ID={value!r} is not a number: set it to a domain id (0-232), or unset it "
                          "(a free domain is then chosen)")
    return int(value)


def claim_domain(requested: int | None = None, role: str = "bench") -> int:
    """Claim a ROS domain for this process and export ``ROS_DOMAIN_ID``; returns the id.

    ``role``:

    - ``bench``: a bench with a graph of its own (the domain and its bench slot);
    - ``nodes``: a node set kept up for benches in other processes (the domain only);
    - ``join``: a bench on nodes started elsewhere in ``$ROS_DOMAIN_ID`` (the bench slot only, so
      two benches never drive one node set at once).

    ``requested`` (or ``$ROS_DOMAIN_ID``) is honoured but still claimed, so a clash is refused
    rather than silently mixing two campaigns' topics; without one a free id is chosen.
    """
    localhost_env()
    if requested is None:
        requested = domain_from_env()
    locks = {"bench": lambda d: [str(d), f"{d}.bench"], "nodes": lambda d: [str(d)],
             "join": lambda d: [f"{d}.bench"]}[role]
    if role == "join" and requested is None:
        raise DomainError("a bench on nodes started elsewhere needs their domain: set ROS_DOMAIN_ID to the one "
                          "hdd-launch printed (or the one you started the nodes in)")
    if requested is not None:
        if not _hold(locks(requested)):
            if role == "join":
                raise DomainError(f"ROS domain {requested}: another bench is running a campaign on these nodes; "
                                  "wait until it ends (one campaign at a time per node set)")
            raise DomainError(f"ROS domain {requested} is in use by another bench on this machine; "
                              f"unset ROS_DOMAIN_ID (a free domain is then chosen) or pick another; to run a "
                              f"campaign on the nodes kept up there, use bench_node or --mode external")
        _claims.append((requested, locks(requested)))
        os.environ["ROS_DOMAIN_ID"] = str(requested)
        return requested
    order = list(CANDIDATES)
    random.Random(os.getpid()).shuffle(order)
    for d in order:
        if _hold(locks(d)):
            _claims.append((d, locks(d)))
            os.environ["ROS_DOMAIN_ID"] = str(d)
            return d
    raise DomainError("no free ROS domain id among 1-101 on this machine")


def release_domain(domain: int) -> None:
    """Release the last claim of ``domain`` this process made, and only its locks (a bench that ends
    on a node set of this process leaves the node set's claim standing)."""
    for i in range(len(_claims) - 1, -1, -1):
        if _claims[i][0] == domain:
            for name in _claims.pop(i)[1]:
                fd = _held.pop(name, None)
                if fd is not None:
                    os.close(fd)
            return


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
