"""A user's controller, declared outside the bench, in every execution mode: the same samples in
direct, single and processes, compiled or as a Python step; a plugin that raises, returns a command
that is not finite, or never answers fails its run with its name and the reason, leaves a readable
bag of what was recorded, and the campaign goes on."""
import os
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from hdd_bench.bags.reader import read_run_bag
from hdd_bench.run.session import Bench
from hdd_common.params import ConfigError

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import user_controllers as uc  # noqa: E402 - from tests/, put on sys.path above

USER = {s.name: s for s in (uc.GAIN_FF, uc.LEAKY_FF, uc.RAISES, uc.NOT_FINITE, uc.NOT_FINITE_COMPILED, uc.SILENT)}
RUN = dict(duration_s=0.02, bench={"settle_s": 0.0})


@pytest.fixture(autouse=True)
def _tests_on_the_path(monkeypatch):
    # the nodes of processes mode load the declarations by locator (user_controllers:NAME)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]))


def _signals(path):
    bag = read_run_bag(path)
    return bag, {s: v for s, v in bag.signals.items()}


def test_a_user_controller_gives_the_same_samples_in_every_mode(tmp_path):
    controllers = ["servo", "gain_ff", "leaky_ff"]      # a Python step and a compiled one, in one set
    bags = {}
    for mode in ("direct", "single", "processes"):
        with Bench(mode, tmp_path / mode, controllers=USER) as bench:
            out = bench.run("sine100", controllers, **RUN)
        assert out.ok, out.status
        bags[mode] = _signals(out.bag)
    direct, sig = bags["direct"]
    # the Python step made the direct run go per sample, and the run says so once
    assert any("gain_ff has no compiled step" in w for w in direct.status["warnings"])
    assert np.any(sig["u_gain_ff"] != 0) and np.any(sig["u_leaky_ff"] != 0)
    # the command sum is the wiring's: the controllers' commands in name order
    np.testing.assert_array_equal(sig["u_cmd"], ((0.0 + sig["u_gain_ff"]) + sig["u_leaky_ff"]) + sig["u_servo"])
    for mode in ("single", "processes"):
        other = bags[mode][1]
        assert set(other) == set(sig)
        for name in sig:
            np.testing.assert_array_equal(other[name], sig[name], err_msg=f"{mode}: {name}")
    assert bags["processes"][0].config["controller_declarations"]["leaky_ff"]["inputs"] == [
        ["base_accel_meas", 0], ["u_servo", 1]]


def test_the_compiled_user_step_joins_the_fused_loop(tmp_path):
    """With every controller compiled, the run takes the fused loop (no per-sample note), and its
    samples equal the per-sample path's (forced here with a Python-step controller of gain 0)."""
    with Bench("direct", tmp_path, controllers=USER) as bench:
        fused = bench.run("sine100", ["servo", "leaky_ff"], **RUN)
        mixed = bench.run("sine100", ["servo", "leaky_ff", "gain_ff"], params={"gain_ff": {"gain": 0.0}},
                          run_id="mixed", **RUN)
    f, m = read_run_bag(fused.bag), read_run_bag(mixed.bag)
    assert not f.status["warnings"] and m.status["warnings"]
    for name in ("pes", "u_leaky_ff", "u_servo", "dac_v"):
        np.testing.assert_array_equal(f.signals[name], m.signals[name], err_msg=name)


@pytest.mark.parametrize("mode", ["direct", "single"])
def test_a_plugin_that_raises_or_goes_non_finite_fails_its_run_and_the_campaign_goes_on(tmp_path, mode):
    cases = {"raises": "raised RuntimeError: the plugin's own bug", "not_finite": "command nan is not a finite number"}
    if mode == "direct":
        cases["not_finite_compiled"] = "command nan is not a finite number"
    with Bench(mode, tmp_path, controllers=USER) as bench:
        for name, reason in cases.items():
            out = bench.run("sine100", ["servo", name], **RUN)
            assert out.status == f"failed: {name}: {reason} (t={uc.FAIL_AT * 50e-6:.6f} s)"
            bag = read_run_bag(out.bag)              # readable, with every sample before the failure
            assert bag.status["samples"] == uc.FAIL_AT == bag.signals["pes"].size
            assert np.all(np.isfinite(bag.signals[f"u_{name}"]))
        after = bench.run("sine100", "fb", **RUN)    # the bench goes on with the next run
    assert after.ok and after.samples == 400


def test_a_plugin_that_never_answers_is_named_as_stalled(tmp_path):
    with Bench("processes", tmp_path, controllers=USER) as bench:
        out = bench.run("sine100", ["servo", "silent"], bench={"settle_s": 0.0, "stall_timeout_s": 2.0},
                        duration_s=0.02)
        assert out.status.startswith("failed: silent stalled at t=") and "/silent/command" in out.status
        # and where the node is: in the plugin's own step (its process's stacks, taken before the kill)
        assert re.search(r"; silent at \S*user_controllers[.]py:\d+ in step", out.status), out.status
        bag = read_run_bag(out.bag)
        assert 0 < bag.status["samples"] <= uc.FAIL_AT + 16       # what was recorded, up to the window
        assert bench.run("sine100", "fb", **RUN).ok


def test_an_unknown_controller_or_input_is_refused_before_anything_runs(tmp_path):
    with pytest.raises(ConfigError, match=r"unknown controller\(s\) not_a_controller; registered: .*servo"):
        Bench("direct", tmp_path).run("sine100", ["servo", "not_a_controller"])
    campaign = tmp_path / "c.yaml"
    campaign.write_text("controller_sets:\n  mine: {controllers: [servo, nope]}\n"
                        "runs:\n  - {profiles: [sine40], controllers: [mine]}\n")
    from hdd_bench.plans.campaign_file import load_campaign
    with pytest.raises(ConfigError, match=rf"{campaign}: controller set 'mine': unknown controller\(s\) nope"):
        load_campaign(campaign)
    campaign.write_text("external_controllers:\n  ext: {inputs: [{signal: pes_adcc}], command: u_ext}\n"
                        "runs:\n  - {profiles: [sine40], controllers: [fb]}\n")
    with pytest.raises(ConfigError, match="ext.*reads 'pes_adcc', which is no readable signal; readable: pes_adc"):
        load_campaign(campaign)
    assert not any(tmp_path.iterdir()) or all(p.suffix == ".yaml" for p in tmp_path.iterdir())


def test_a_declaration_travels_to_another_process_by_its_locator():
    """A population's workers get each run's declarations by ``module:ATTR``, as a node process
    does; one changed after loading, or whose locator does not load here, travels whole."""
    import dataclasses
    import pickle
    import subprocess

    from hdd_common.registry import registered

    servo = registered()["servo"]
    assert len(pickle.dumps(servo)) < 300             # a name, not code: numba pickles a step by value
    # in a fresh process: the module's own compiled step, not one rebuilt from pickled code, and
    # the same object for every run that process is given
    check = ("import pickle, sys; from hdd_controllers.plugins import SERVO; b = sys.stdin.buffer.read(); "
             "s = pickle.loads(b); assert s.kernel_step is SERVO.kernel_step, s.kernel_step; "
             "assert pickle.loads(b) is s; print(s.source)")
    r = subprocess.run([sys.executable, "-c", check], input=pickle.dumps(servo), capture_output=True, timeout=120)
    assert r.returncode == 0, r.stderr.decode()[-2000:]
    assert r.stdout.decode().strip() == servo.source

    changed = dataclasses.replace(uc.GAIN_FF, make_core=uc.Leaky)
    assert pickle.loads(pickle.dumps(changed)).make_core is uc.Leaky
    nowhere = dataclasses.replace(uc.GAIN_FF, locator="no_such_module:GAIN_FF")
    assert pickle.loads(pickle.dumps(nowhere)) == nowhere
