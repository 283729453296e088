"""The direct mode's fused loop, composed from the wiring and the run's controller declarations.

For a set of controllers that all have a compiled step, this writes the lockstep loop of
:mod:`hdd_common.wiring` as the source of a small module (shaker value in, plant output, sensor
readings, every controller's step with its declared inputs, the command sum in the wiring's order,
the plant update with the shaker's value routed by ``profile.target``), stores it in the numba
cache folder under a name that hashes the composition and the plugins' sources, and compiles it
with the others: a user's compiled controller joins the loop exactly as the built-in ones do, and
the machine code is cached across processes.

The loop returns ``(samples done, -1)``, or ``(i, j)`` at the first command that is not finite
(sample ``i`` of the block, controller ``j``; the command in ``bad[0]``).  A compiled step that
raises takes the loop down with its exception (numba can catch it only without its message), so
the loop keeps where it is in ``at``: ``at[0]`` the sample's index in the block, ``at[1]`` the
controller whose step (or snapshot) runs, -1 outside them.  The arrays stay as they were when it
raised, so the caller names the controller and keeps the samples before.

:class:`Composition` also knows the layout both paths share: which signal goes in which row of the
output block, and which signals a lag needs a history of.
"""
from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
from pathlib import Path

from hdd_common.controller import ControllerSpec
from hdd_common.jit import cache_dir
from hdd_common.wiring import summation_order

# the fixed blocks' signals, as the loop names its locals (the topic table's signal names)
PLANT_SIGNALS = ("pes_adc", "pes", "track", "base_accel", "force")
SENSOR_SIGNALS = ("accel_a", "accel_b", "base_accel_meas")
ACTUATION_SIGNALS = ("u_cmd", "dac_v")
NOT_FAILED = -1


class Composition:
    """The layout of one controller set's loop."""

    def __init__(self, specs: dict[str, ControllerSpec]):
        self.specs = specs
        self.names = list(specs)
        self._key = None            # (names, sources hash) of the compiled loop, once asked for
        self.order = summation_order(self.names)
        self.signals = PLANT_SIGNALS + SENSOR_SIGNALS + ACTUATION_SIGNALS + tuple(s.command for s in specs.values())
        self.row = {name: i for i, name in enumerate(self.signals)}
        lags: dict[str, int] = {}
        for s in specs.values():
            for inp in s.inputs:
                if inp.lag > 0:
                    lags[inp.signal] = max(lags.get(inp.signal, 0), inp.lag)
        self.history_signals = sorted(lags)
        self.history_row = {s: i for i, s in enumerate(self.history_signals)}
        self.history_len = max(lags.values(), default=1)
        self.snapshotting = [n for n, s in specs.items() if s.snapshots]
        self.compiled = all(s.kernel_step is not None and (not s.snapshots or s.kernel_snapshot is not None)
                            for s in specs.values())

    def value(self, inp) -> str:
        """The loop's expression for an input: a local of this sample, or a history entry."""
        if inp.lag == 0:
            return inp.signal
        return f"hist[{self.history_row[inp.signal]}, {inp.lag - 1}]"

    # the generated module -------------------------------------------------------------
    def source(self) -> str:
        imports, params, borrows, body = [], [], [], []
        for j, (name, spec) in enumerate(self.specs.items()):
            fn = spec.kernel_step
            imports.append(f"from {fn.py_func.__module__} import {fn.py_func.__name__} as step_{j}")
            params.append(f"c_{j}")
            borrows.append(f"    s_{j} = borrow(c_{j})")
            args = ", ".join(self.value(i) for i in spec.inputs)
            body += [f"        at[1] = {j}",
                     f"        {spec.command} = step_{j}(s_{j}, k, {args})",
                     f"        if not math.isfinite({spec.command}):",
                     f"            bad[0] = {spec.command}",
                     f"            return i, {j}"]
            if spec.snapshots:
                sn = spec.kernel_snapshot
                imports.append(f"from {sn.py_func.__module__} import {sn.py_func.__name__} as snapshot_{j}")
                params += [f"snap_k_{j}", f"snap_w_{j}"]
                body += [f"        if (k + 1) % snap_every[{j}] == 0 or k == samples - 1:",
                         f"            snap_k_{j}[snap_n[{j}]] = k",
                         f"            snap_w_{j}[snap_n[{j}], :] = snapshot_{j}(s_{j})",
                         f"            snap_n[{j}] += 1"]
        by_name = {n: s.command for n, s in self.specs.items()}
        body.append(f"        at[1] = {NOT_FAILED}")
        body.append("        u_cmd = 0.0")
        body += [f"        u_cmd += {by_name[n]}" for n in self.order]
        # the shaker's signal goes to the plant input profile.target names (target: its code)
        body += ["        dac_v = plant_excite(plant_s, u_cmd, target, excitation[i])"]
        body += [f"        out[{r}, i] = {name}" for name, r in self.row.items()]
        for sig, h in self.history_row.items():
            for lag in range(self.history_len - 1, 0, -1):
                body.append(f"        hist[{h}, {lag}] = hist[{h}, {lag - 1}]")
            body.append(f"        hist[{h}, 0] = {sig}")
        lines = [
            f'"""Generated by hdd_bench.run.fused for the controllers {", ".join(self.names)}; do not edit."""',
            "import math", "",
            "from hdd_common.jit import borrow, njit_loop",
            "from hdd_plant.accelerometer import accel_step",
            "from hdd_plant.drive import plant_excite, plant_output",
            *imports, "", "",
            "@njit_loop",
            f"def lockstep_block(plant, accel, {', '.join(params)}, excitation, target, pes_noise, "
            "accel_noise, k0, hist, out, samples, snap_every, snap_n, at, bad):",
            "    plant_s, accel_s = borrow(plant), borrow(accel)",
            *borrows,
            "    for i in range(excitation.size):",
            "        k = k0 + i",
            "        at[0] = i",
            f"        {', '.join(PLANT_SIGNALS)} = plant_output(plant_s, pes_noise[i])",
            f"        {', '.join(SENSOR_SIGNALS)} = accel_step(accel_s, base_accel, accel_noise[i, 0], accel_noise[i, 1])",
            *body,
            f"    return excitation.size, {NOT_FAILED}", ""]
        return "\n".join(lines)

    def plugin_sources_hash(self) -> str:
        """A hash of every source file of the packages that hold the controllers' compiled steps (the
        compiled loop inlines them, so an edit to any must compile it anew).

        Hashed once per process for each set of packages (:func:`sources_hash`), as the numba cache's
        own folder is (:func:`hdd_common.jit.cache_dir`): the steps a process imported are the ones
        it runs, so an edit takes effect in the next process."""
        return sources_hash(tuple(sorted({fn.py_func.__module__.split(".")[0] for s in self.specs.values()
                                          for fn in (s.kernel_step, s.kernel_snapshot) if fn is not None})))

    def compiled_loop(self):
        """The compiled ``lockstep_block`` of this composition (written and imported once)."""
        # the sources are hashed once per process, not once per run: reading and hashing the
        # packages' files is a measurable share of a short population run (docs/performance.md)
        if self._key is None:
            self._key = (tuple(self.names), self.plugin_sources_hash())
        key = self._key
        if key in _LOADED:
            return _LOADED[key]
        text = self.source()
        digest = hashlib.sha256((text + key[1]).encode()).hexdigest()[:16]
        folder = cache_dir() / "fused"
        path = folder / f"fused_{digest}.py"
        if not path.exists():
            folder.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(text)
            os.replace(tmp, path)       # atomic: a parallel worker sees the whole file or none
        name = f"hdd_fused_{digest}"
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
        _LOADED[key] = module.lockstep_block
        return module.lockstep_block


_LOADED: dict[tuple, object] = {}
_HASHED: dict[tuple, str] = {}      # package roots -> the hash of their sources, this process's


def sources_hash(roots: tuple[str, ...]) -> str:
    """A hash of every ``*.py`` file of the packages ``roots`` (top-level names), computed once per
    process and set of packages."""
    if roots not in _HASHED:
        h = hashlib.sha256()
        for root in roots:
            spec = importlib.util.find_spec(root)
            folder = Path(spec.origin).parent if spec and spec.origin else None
            for path in sorted(folder.rglob("*.py")) if folder else ():
                h.update(path.read_bytes())
        _HASHED[roots] = h.hexdigest()[:16]
    return _HASHED[roots]
