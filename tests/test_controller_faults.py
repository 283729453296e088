"""Every fault of a user's controller is a message, in every mode: a compiled step that raises
(inside the direct mode's fused loop), a Python step that raises, a command that is not finite,
and a controller that fails in the stability check before the run.  A run that fails ends with
``failed: <controller>: <reason> (t=... s)``, its bag keeps every sample before the fault, and
the campaign goes on; a failure in the check refuses the run before anything runs.  The Python
API raises only the exceptions it documents, and the command line shows no traceback."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hdd_bench import api
from hdd_bench.bags.reader import read_run_bag
from hdd_bench.campaigns.campaign import run_campaign
from hdd_bench.plans.campaign_file import load_campaign
from hdd_bench.run.session import Bench
from hdd_common.params import ConfigError

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import user_controllers as uc  # noqa: E402 - from tests/, put on sys.path above

USER = {s.name: s for s in (uc.RAISES, uc.NOT_FINITE, uc.NOT_FINITE_COMPILED, uc.RAISES_COMPILED, uc.LOOP_RAISES,
                            uc.LOOP_RAISES_COMPILED, uc.UNTYPABLE)}
RUN = dict(duration_s=0.02, bench={"settle_s": 0.0})
T_FAIL = f"(t={uc.FAIL_AT * 50e-6:.6f} s)"
COMPILED_RAISE = "raised ValueError: the compiled step's own bug"
PYTHON_RAISE = "raised RuntimeError: the plugin's own bug"


@pytest.fixture(autouse=True)
def _tests_on_the_path(monkeypatch):
    # the nodes of processes mode load the declarations by locator (user_controllers:NAME)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]))


def _check_failed_run(out, name: str, reason: str) -> None:
    """The run's status, its structured status and its bag: every sample before the fault."""
    assert out.status == f"failed: {name}: {reason} {T_FAIL}"
    assert not out.ok
    st = out.run_status
    assert (st.state, st.cause, st.node, st.reason) == ("failed", "controller", name, reason)
    assert st.t_s == pytest.approx(uc.FAIL_AT * 50e-6)
    bag = read_run_bag(out.bag)
    assert bag.status["samples"] == uc.FAIL_AT == bag.signals["pes"].size
    assert np.all(np.isfinite(bag.signals[f"u_{name}"])) and np.all(np.isfinite(bag.signals["pes"]))
    assert bag.run_status == st


def test_a_compiled_step_that_raises_in_the_fused_loop_ends_its_run_with_its_name(tmp_path):
    with Bench("direct", tmp_path, controllers=USER) as bench:
        out = bench.run("sine100", ["servo", "raises_compiled"], **RUN)
        _check_failed_run(out, "raises_compiled", COMPILED_RAISE)
        # the run took the fused loop (every controller compiled): no per-sample note
        assert not read_run_bag(out.bag).status["warnings"]
        assert bench.run("sine100", "fb", **RUN).ok       # the bench goes on


def test_the_samples_before_a_compiled_fault_are_those_of_a_run_without_it(tmp_path):
    """The fused loop stopped inside sample FAIL_AT: what it kept is the same run's first samples."""
    with Bench("direct", tmp_path, controllers=USER) as bench:
        bad = bench.run("sine100", ["servo", "raises_compiled"], **RUN)
        good = bench.run("sine100", ["servo", "not_finite_compiled"], params={"not_finite_compiled": {"gain": -1.5e-3}},
                         duration_s=uc.FAIL_AT * 50e-6 * 0.5, bench={"settle_s": 0.0})
    assert good.ok, good.status
    b, g = read_run_bag(bad.bag), read_run_bag(good.bag)
    n = g.signals["pes"].size
    for name in ("pes", "u_servo", "u_cmd", "dac_v"):
        np.testing.assert_array_equal(b.signals[name][:n], g.signals[name], err_msg=name)
    np.testing.assert_array_equal(b.signals["u_raises_compiled"][:n], g.signals["u_not_finite_compiled"])


@pytest.mark.parametrize("name, reason", [
    ("raises", PYTHON_RAISE),
    ("not_finite", "command nan is not a finite number"),
    ("not_finite_compiled", "command nan is not a finite number"),
])
def test_a_python_step_or_a_non_finite_command_ends_its_run_in_direct_mode(tmp_path, name, reason):
    with Bench("direct", tmp_path, controllers=USER) as bench:
        _check_failed_run(bench.run("sine100", ["servo", name], **RUN), name, reason)


def test_a_compiled_step_numba_cannot_compile_fails_its_run_naming_it(tmp_path):
    with Bench("direct", tmp_path, controllers=USER) as bench:
        out = bench.run("sine100", ["servo", "untypable"], **RUN)
        assert out.status.startswith("failed: untypable: raised TypingError: ")
        assert out.status.endswith("(t=0.000000 s)")
        assert "user_controllers.py" in out.status           # numba's account of where
        assert out.run_status.node == "untypable" and out.samples == 0
        assert bench.run("sine100", "fb", **RUN).ok


def test_a_failure_reason_that_raises_itself_still_names_the_fault():
    from hdd_common.controller import failure_reason, fault_text

    class Explains:
        def failure_reason(self, k):
            raise KeyError(k)
    assert failure_reason(object(), 3, float("inf")) == "command inf is not a finite number"
    assert failure_reason(Explains(), 3, float("nan")) == ("command nan is not a finite number "
                                                           "(its failure_reason raised KeyError: 3)")
    assert fault_text("my_ff", "raised ValueError: x", 0.002) == "my_ff: raised ValueError: x (t=0.002000 s)"


def _campaign(tmp_path: Path, bad_set: str, bench: str = "{duration_s: 0.02, settle_s: 0.0}") -> Path:
    camp = tmp_path / "c.yaml"
    camp.write_text(f"campaign: faults\ncontroller_sets:\n  bad: {{controllers: [servo, {bad_set}]}}\n"
                    f"runs:\n  - profiles: [sine100]\n    controllers: [bad, fb]\n    bench: {bench}\n")
    return camp


def test_a_campaign_goes_on_past_a_run_whose_compiled_step_raised(tmp_path):
    summary = run_campaign(_campaign(tmp_path, "raises_compiled"), tmp_path / "out", quiet=True, controllers=USER)
    bad, good = summary["runs"]["sine100_bad"], summary["runs"]["sine100_fb"]
    assert bad["status"] == f"failed: raises_compiled: {COMPILED_RAISE} {T_FAIL}"
    assert bad["samples"] == uc.FAIL_AT
    assert bad["run_status"]["node"] == "raises_compiled" and bad["run_status"]["cause"] == "controller"
    assert good["status"] == "ok" and good["samples"] == 400 and good["run_status"]["state"] == "ok"
    on_disk = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert on_disk["runs"]["sine100_bad"]["run_status"] == bad["run_status"]


@pytest.mark.parametrize("name, reason", [("loop_raises", PYTHON_RAISE), ("loop_raises_compiled", COMPILED_RAISE)])
def test_a_controller_that_fails_in_the_stability_check_refuses_its_run_before_anything_runs(tmp_path, name, reason):
    with Bench("direct", tmp_path / "bench", controllers=USER) as bench:
        with pytest.raises(ConfigError) as refused:
            bench.run("sine100", ["servo", name], **RUN)
        text = str(refused.value)
        assert f"failed: {name}: {reason} {T_FAIL}" in text
        assert "stability check" in text and "bench.allow_unstable: true" in text
        # with the check skipped, the run itself shows the fault
        out = bench.run("sine100", ["servo", name], duration_s=0.02, bench={"settle_s": 0.0, "allow_unstable": True})
        _check_failed_run(out, name, reason)
    # in a campaign: the whole campaign is refused before its first run, naming the run
    with pytest.raises(ConfigError, match=rf"runs\[0\] \(sine100_bad\): .*failed: {name}: "):
        load_campaign(_campaign(tmp_path, name), USER)
    with pytest.raises(ConfigError):
        run_campaign(_campaign(tmp_path, name), tmp_path / "out", quiet=True, controllers=USER)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("mode", ["single", "processes"])
def test_graph_modes_word_a_compiled_fault_as_the_direct_mode_does_and_go_on(tmp_path, mode):
    with Bench(mode, tmp_path, controllers=USER) as bench:
        out = bench.run("sine100", ["servo", "raises_compiled"], **RUN)
        assert out.status == f"failed: raises_compiled: {COMPILED_RAISE} {T_FAIL}"
        st = out.run_status
        assert (st.state, st.cause, st.node, st.reason) == ("failed", "controller", "raises_compiled", COMPILED_RAISE)
        bag = read_run_bag(out.bag)          # readable: the samples recorded before the fault
        assert 0 < bag.status["samples"] <= uc.FAIL_AT
        assert np.all(np.isfinite(bag.signals["u_raises_compiled"]))
        assert bench.run("sine100", "fb", **RUN).ok


def test_a_graph_node_that_refuses_its_configure_gives_its_reason_in_the_status(tmp_path):
    """A core whose compiled steps cannot be loaded fails its node's configure: the node says why
    on the fault topic, so the run's status has the reason, not only the node's log."""
    with Bench("single", tmp_path, controllers={**USER, "unloadable": uc.UNLOADABLE}) as bench:
        out = bench.run("sine100", ["servo", "unloadable"], **RUN)
        assert out.status == ("failed: unloadable: configure refused: RuntimeError: its compiled step could "
                              "not be loaded"), out.status
        assert read_run_bag(out.bag).status["samples"] == 0
        assert bench.run("sine100", "fb", **RUN).ok       # no fault of that configure reaches this run


def test_reusing_a_run_id_in_one_bench_is_refused_naming_the_id_and_the_fix(tmp_path):
    with Bench("direct", tmp_path) as bench:
        first = bench.run("sine100", "fb", run_id="mine", **RUN)
        with pytest.raises(ConfigError, match=r"run mine: .*mine exists already .*run_id=.*another out folder"):
            bench.run("sine100", "fb", run_id="mine", **RUN)
    assert first.ok and read_run_bag(first.bag).status["samples"] == 400      # untouched


def test_the_api_documents_and_exports_every_exception_it_raises():
    for name in ("ConfigError", "BagError", "GraphError", "DomainError", "ReplayRefused", "ReplayIncomplete"):
        exc = getattr(api, name)
        assert issubclass(exc, Exception) and name in api.__all__ and f":class:`{name}`" in api.__doc__
    assert "RunStatus" in api.__all__ and api.RunStatus.__name__ == "RunStatus"
    assert "does not raise" in api.__doc__ and "ok``\nFalse" in api.__doc__


def test_the_command_line_reports_a_controller_fault_and_a_refused_check_without_a_traceback(tmp_path):
    env = uc.installed_env(tmp_path, ("raises_compiled", "loop_raises"))

    def campaign(bad_set, out):
        return subprocess.run([sys.executable, "-m", "hdd_bench.cli", "campaign", str(_campaign(tmp_path, bad_set)),
                               "--out", str(tmp_path / out)], capture_output=True, text=True, env=env, timeout=900)
    r = campaign("raises_compiled", "out")
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
    assert f"sine100_bad: failed: raises_compiled: {COMPILED_RAISE} {T_FAIL}" in r.stderr
    assert (tmp_path / "out" / "sine100_fb" / "metadata.yaml").exists()       # the campaign went on
    r = campaign("loop_raises", "refused")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.startswith("hdd-bench: error: ") and f"failed: loop_raises: {PYTHON_RAISE} {T_FAIL}" in r.stderr
    assert not (tmp_path / "refused").exists()
