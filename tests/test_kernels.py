"""The compiled steps: one implementation of each block, whether a node calls it one sample at a
time or the direct mode's fused loop inlines it, and a cache that follows every edit."""
import re
from pathlib import Path
from typing import NamedTuple

import numpy as np

from hdd_bench.run.build import build_run
from hdd_bench.run.direct import Cores, simulate_block
from hdd_common.jit import KERNEL_MODULES
from hdd_plant.drive import sum_commands

SRC = Path(__file__).resolve().parents[1] / "src"


class _Kernel(NamedTuple):
    gain: float
    state: np.ndarray
    inner: tuple


def test_a_borrowed_kernel_keeps_its_names_and_writes_through_to_its_arrays():
    from numba import njit

    from hdd_common.jit import borrow

    @njit
    def step(kern):
        k = borrow(kern)
        k.state[0] += k.gain
        k.inner[0][1] = 2.0 * k.gain
        return k.state[0]
    kern = _Kernel(1.5, np.zeros(3), (np.zeros(2),))
    assert step(kern) == 1.5 and step(kern) == 3.0
    assert kern.state[0] == 3.0 and kern.inner[0][1] == 3.0


def test_every_module_with_a_compiled_step_keys_the_cache():
    found = set()
    for path in SRC.glob("*/*/*.py"):
        if re.search(r"^@njit\b", path.read_text(), flags=re.M):
            found.add(f"{path.parent.name}.{path.stem}")
    assert found - {"hdd_common.jit"} <= set(KERNEL_MODULES), "add the module to hdd_common.jit.KERNEL_MODULES"


def step_by_step(cores: Cores, excitation: np.ndarray) -> dict[str, np.ndarray]:
    """The lockstep order of the nodes written out by hand for servo + FxLMS + observer, one Python
    call per core per sample (each core's own ``step``, as the graph's nodes call it)."""
    out = {s: np.zeros(excitation.size) for s in ("pes", "u_servo", "u_fxlms", "u_dob", "dac_v", "base_accel_meas")}
    c = cores.controllers
    u_servo_prev = 0.0
    for i, e in enumerate(excitation):
        y = cores.plant.output()
        a_a, a_b, a_m = cores.accel.step(y.base_accel)
        commands = {"servo": c["servo"].step(y.pes_adc_m),
                    "fxlms_ff": c["fxlms_ff"].step(a_m, y.pes_adc_m),
                    "disturbance_observer": c["disturbance_observer"].step(y.pes_adc_m, u_servo_prev)}
        u_servo_prev = commands["servo"]
        v = cores.plant.update(sum_commands(commands), e, 0.0)
        for name, value in (("pes", y.pes_true_m), ("u_servo", commands["servo"]), ("u_fxlms", commands["fxlms_ff"]),
                            ("u_dob", commands["disturbance_observer"]), ("dac_v", v), ("base_accel_meas", a_m)):
            out[name][i] = value
    return out


def _adapting_full_set():
    return build_run("sine100", "fxlmsdob", bench={"duration_s": 0.05, "settle_s": 0.0},
                     layers=[("test: adapting", {"fxlms_ff": {"mode": "adapt"}})])


def test_the_composed_fused_loop_and_the_per_sample_steps_give_the_same_floats():
    cfg = _adapting_full_set()
    fused, single = Cores(cfg), Cores(cfg)
    assert fused.compiled
    n = 600
    exc = fused.shaker.block(n)
    single.shaker.block(n)
    out = {s: np.zeros(n) for s in fused.layout.signals}
    assert simulate_block(fused, exc, "base", out, 0, n) == n
    ref = step_by_step(single, exc)
    assert np.any(ref["u_fxlms"] != 0) and np.any(ref["u_dob"] != 0)
    for name, values in ref.items():
        np.testing.assert_array_equal(out[name], values, err_msg=name)
    np.testing.assert_array_equal(fused.controllers["fxlms_ff"].weights, single.controllers["fxlms_ff"].weights)


def test_the_python_path_gives_the_fused_loops_floats_across_blocks():
    """The per-sample path (taken when a controller has no compiled step) against the fused loop,
    in two blocks, so the lagged inputs' history carries over between blocks in both."""
    cfg = _adapting_full_set()
    fused, python = Cores(cfg), Cores(cfg)
    python.layout.compiled = False
    for cores in (fused, python):
        exc = cores.shaker.block(700)
        cores.out = {s: np.zeros(700) for s in cores.layout.signals}
        parts = [{s: np.zeros(350) for s in cores.layout.signals} for _ in range(2)]
        simulate_block(cores, exc[:350], "base", parts[0], 0, 700)
        simulate_block(cores, exc[350:], "base", parts[1], 350, 700)
        cores.out = {s: np.concatenate([parts[0][s], parts[1][s]]) for s in cores.layout.signals}
    for name in fused.layout.signals:
        np.testing.assert_array_equal(python.out[name], fused.out[name], err_msg=name)
