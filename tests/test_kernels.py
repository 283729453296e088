"""The compiled steps: one implementation of each block, whether a node calls it one sample at a
time or the direct mode's fused loop inlines it, and a cache that follows every edit."""
import re
from pathlib import Path

import numpy as np

from hdd_bench.config import build_run
from hdd_bench.direct import SIGNALS, Cores, simulate_block
from hdd_plant.drive import sum_commands
from hdd_plant.jit import KERNEL_MODULES

SRC = Path(__file__).resolve().parents[1] / "src"


def test_every_module_with_a_compiled_step_keys_the_cache():
    found = set()
    for path in SRC.glob("*/*/*.py"):
        if re.search(r"^@njit\b", path.read_text(), flags=re.M):
            found.add(f"{path.parent.name}.{path.stem}")
    assert found - {"hdd_plant.jit"} <= set(KERNEL_MODULES), "add the module to hdd_plant.jit.KERNEL_MODULES"


def step_by_step(cores: Cores, excitation: np.ndarray) -> dict[str, np.ndarray]:
    """The lockstep order of the nodes, one Python call per block per sample."""
    out = {s: np.zeros(excitation.size) for s in ("pes", "u_servo", "u_fxlms", "u_dob", "dac_v", "base_accel_meas")}
    u_servo_prev = 0.0
    for i, e in enumerate(excitation):
        y = cores.plant.output()
        a_a, a_b, a_m = cores.accel.step(y.base_accel)
        commands = {"servo": cores.servo.step(y.pes_adc_m),
                    "fxlms_ff": cores.fxlms.step(a_m, y.pes_adc_m),
                    "disturbance_observer": cores.dob.step(y.pes_adc_m, u_servo_prev)}
        u_servo_prev = commands["servo"]
        v = cores.plant.update(sum_commands(commands), e, 0.0)
        for name, value in (("pes", y.pes_true_m), ("u_servo", commands["servo"]), ("u_fxlms", commands["fxlms_ff"]),
                            ("u_dob", commands["disturbance_observer"]), ("dac_v", v), ("base_accel_meas", a_m)):
            out[name][i] = value
    return out


def test_the_fused_loop_and_the_per_sample_steps_give_the_same_floats():
    cfg = build_run("sine100", "fxlmsdob", bench={"duration_s": 0.05, "settle_s": 0.0},
                    layers=[("test: adapting", {"fxlms_ff": {"mode": "adapt"}})])
    fused, single = Cores(cfg), Cores(cfg)
    n = 600
    exc = fused.shaker.block(n)
    single.shaker.block(n)
    out = {s: np.zeros(n) for s in SIGNALS}
    assert simulate_block(fused, exc, "base", out, 0, n) == n
    ref = step_by_step(single, exc)
    assert np.any(ref["u_fxlms"] != 0) and np.any(ref["u_dob"] != 0)
    for name, values in ref.items():
        np.testing.assert_array_equal(out[name], values, err_msg=name)
    np.testing.assert_array_equal(fused.fxlms.weights, single.fxlms.weights)
