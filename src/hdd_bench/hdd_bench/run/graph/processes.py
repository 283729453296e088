"""The nodes a graph can run and their processes: each node's class or command, the launcher's
process table (``processes`` mode), what /proc says of a process (stopped or not, CPU time, its
signal handlers), and where a running node process is (its stacks, on request)."""
from __future__ import annotations

import ctypes
import importlib.util
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

from hdd_common.registry import registered

# the fixed blocks' nodes; every controller's node is the generic one (hdd_common.controller_node)
BASE_NODE_CLASSES = {"shaker": ("hdd_shaker.shaker_node", "ShakerNode"),
                     "drive_plant": ("hdd_plant.drive_plant_node", "DrivePlantNode"),
                     "accel_pair": ("hdd_plant.accel_pair_node", "AccelPairNode")}


def installed_executable(module: str) -> str | None:
    """The console script of node module ``module`` (``hdd_shaker.shaker_node``: executable
    ``shaker_node`` of package ``hdd_shaker``) as a colcon install has it, what ``ros2 run`` would
    start: ``<prefix>/lib/<package>/<executable>`` in the first prefix of ``AMENT_PREFIX_PATH``
    holding it.  Only when the package this process imports lives in that same prefix, so that the
    node runs the bench's own code (a copy install, merged or not); else None (a pip or editable
    install, or a symlink install, whose code is the source folder): ``python -m`` then."""
    package, executable = module.split(".")[0], module.split(".")[-1]
    found = importlib.util.find_spec(package)
    if found is None or not found.origin:
        return None
    origin = Path(os.path.abspath(found.origin))
    for prefix in filter(None, os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)):
        exe = Path(prefix) / "lib" / package / executable
        if exe.is_file() and os.access(exe, os.X_OK):
            return str(exe) if origin.is_relative_to(os.path.abspath(prefix)) else None
    return None


def node_command(name: str, spec=None) -> list[str]:
    """The command that starts a node's process: its installed executable in a colcon install
    (:func:`installed_executable`), else ``python -m`` its module; a controller's is the generic
    node's, ``controller_node NAME`` (or its declaration's ``module:ATTR`` when it is not
    registered)."""
    if name in BASE_NODE_CLASSES:
        module, args = BASE_NODE_CLASSES[name][0], []
    else:
        module = "hdd_common.controller_node"
        args = [name if name in registered() or spec is None or not spec.locator else spec.locator]
    exe = installed_executable(module)
    return ([exe] if exe else [sys.executable, "-m", module]) + args


def node_names() -> list[str]:
    """Every node a launcher can start: the fixed blocks and each registered controller."""
    return list(BASE_NODE_CLASSES) + list(registered())


def die_with_parent() -> None:
    """In the child: get SIGTERM when the bench dies, so no node outlives it."""
    try:
        ctypes.CDLL("libc.so.6").prctl(1, signal.SIGTERM)   # PR_SET_PDEATHSIG
    except OSError:
        pass


# a node program writes its Python stacks to its log on this signal (hdd_common.env.stacks_on_request)
STACKS_SIGNAL = signal.SIGUSR1
_FRAME = re.compile(r'^\s*File "(?P<file>[^"]*)", line (?P<line>\d+) in (?P<func>.*)$')


def catches_signal(pid: int, sig: int) -> bool:
    """Whether process ``pid`` has a handler for ``sig`` (``SigCgt`` in ``/proc/<pid>/status``):
    sent to one without, most signals end the process."""
    try:
        with open(f"/proc/{pid}/status") as f:
            caught = next((int(line.split()[1], 16) for line in f if line.startswith("SigCgt:")), 0)
    except (OSError, ValueError):
        return False
    return bool(caught >> (sig - 1) & 1)


def innermost_frames(dump: str) -> list[str]:
    """Each thread's innermost frame of code in a file in a ``faulthandler`` dump (the import
    machinery's frozen frames passed over: a thread in an import shows the ``import`` line), as
    ``package/module.py:line in function`` (the file's last two path parts), in the dump's order
    (the thread that took the signal is marked "Current thread"; at a node's start it is the
    only one)."""
    frames, looking = [], False
    for line in dump.splitlines():
        if _thread_header(line):
            looking = True
            continue
        m = _FRAME.match(line)
        if looking and m and not m["file"].startswith("<frozen"):
            where = "/".join(Path(m["file"]).parts[-2:])
            frames.append(f"{where}:{m['line']} in {m['func'].strip()}")
            looking = False
    return frames


def _thread_header(line: str) -> bool:
    """Whether a line of a ``faulthandler`` dump starts a thread's stack."""
    return line.rstrip().endswith("(most recent call first):")


def _dump_line(line: str) -> bool:
    """Whether a log line is part of a stacks dump (:func:`innermost_frames`)."""
    return bool(_FRAME.match(line)) or _thread_header(line)


class NodeProcesses:
    """The launcher's process table: one OS process per node, logs under ``log_dir``."""

    def __init__(self, log_dir: Path):
        self.log_dir = Path(log_dir)
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, spec=None) -> None:
        if name in self.procs and self.procs[name].poll() is None:
            return
        self.log_dir.mkdir(parents=True, exist_ok=True)
        log = open(self.log_dir / f"{name}.log", "ab")
        cmd = node_command(name, spec) + ["--ros-args", "-r", f"__node:={name}", "-p", "use_sim_time:=true"]
        self.procs[name] = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                            env=dict(os.environ), preexec_fn=die_with_parent)
        log.close()

    def alive(self, name: str) -> bool:
        return name in self.procs and self.procs[name].poll() is None

    def describe(self, name: str) -> str:
        """The node process's state and the last line of its log, for an error message; a process
        that runs also says where its threads are (:meth:`stacks`: a node that never answers
        shows whether it is stuck in an import, in rclpy's start or in its middleware)."""
        p = self.procs.get(name)
        state = ("not started" if p is None else f"process {p.pid} running" if p.poll() is None
                 else f"process {p.pid} ended with {p.returncode}")
        log = self.log_dir / f"{name}.log"
        try:
            lines = [line for line in log.read_text(errors="replace").strip().splitlines() if not _dump_line(line)]
        except OSError:
            lines = []
        frames = self.stacks(name) if p is not None and p.poll() is None else []
        if frames:
            state += f", at {'; '.join(frames)}"
        where = f"log {log}" + (" (its stacks at the end)" if frames else "")
        return f"{state}; {where}" + (f": {lines[-1][-200:]}" if lines else " has nothing else" if frames else " is empty")

    def stacks(self, name: str, wait_s: float = 2.0) -> list[str]:
        """Where the threads of ``name``'s running process are: each one's innermost frame
        (:func:`innermost_frames`), from the stacks it writes to its log on :data:`STACKS_SIGNAL`
        (the process goes on).  Empty when it has no handler for that signal or the kernel shows
        it stopped (SIGSTOP, a debugger: it cannot answer), neither then sent the signal, or when
        it writes nothing within ``wait_s`` [s]."""
        p = self.procs.get(name)
        log = self.log_dir / f"{name}.log"
        if p is None or p.poll() is not None or not catches_signal(p.pid, STACKS_SIGNAL) \
                or stopped_processes({name: p.pid}):
            return []
        try:
            start = log.stat().st_size
            os.kill(p.pid, STACKS_SIGNAL)
            deadline, seen = time.monotonic() + wait_s, start
            while time.monotonic() < deadline:
                time.sleep(0.05)
                size = log.stat().st_size
                if start < size == seen:         # written, and done writing
                    break
                seen = size
            with open(log, "rb") as f:
                f.seek(start)
                return innermost_frames(f.read().decode(errors="replace"))
        except OSError:         # the process gone meanwhile (ProcessLookupError), its log removed
            return []

    def pids(self) -> dict[str, int]:
        return {n: p.pid for n, p in self.procs.items() if p.poll() is None}

    def kill(self, name: str) -> None:
        """End a node that stopped answering (SIGKILL works on a stopped process too)."""
        p = self.procs.pop(name, None)
        if p is not None and p.poll() is None:
            p.kill()
            p.wait()

    def stop(self, name: str, timeout: float = 5.0) -> None:
        p = self.procs.pop(name, None)
        if p is None or p.poll() is not None:
            return
        p.send_signal(signal.SIGINT)
        try:
            p.wait(timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()

    def stop_all(self) -> None:
        for name in list(self.procs):
            self.stop(name)


def _proc_stat(pid: int) -> list[str]:
    """The fields of ``/proc/<pid>/stat`` after the command name, from the state on."""
    with open(f"/proc/{pid}/stat") as f:
        return f.read().rsplit(")", 1)[1].split()


def process_cpu_s(pid: int) -> float:
    """User and system CPU time of process ``pid`` so far [s] (Linux /proc)."""
    fields = _proc_stat(pid)
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def stopped_processes(pids: dict[str, int]) -> list[str]:
    """The names in ``pids`` (name: pid) whose process is stopped by a signal or a tracer (state
    T or t): a lockstep that stalls behind one is that process's doing, whatever the topics say."""
    stopped = []
    for name, pid in pids.items():
        try:
            if _proc_stat(pid)[0] in ("T", "t"):
                stopped.append(name)
        except (OSError, IndexError):
            continue
    return sorted(stopped)


def processes_cpu_s(pids: dict[str, int], since: dict | None = None) -> dict[str, float]:
    """CPU time [s] of each process in ``pids`` (name: pid), so far or ``since`` an earlier reading
    of the same; a process gone is left out.  A graph run's lockstep and its floor use it alike."""
    out = {}
    for name, pid in pids.items():
        if since is not None and name not in since:
            continue
        try:
            now = process_cpu_s(pid)
        except (OSError, IndexError, ValueError):
            continue
        out[name] = now if since is None else round(now - since[name], 3)
    return out
