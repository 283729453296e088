"""A ROS node written by someone else, importing nothing of the bench (rclpy and standard
messages only), is a controller in a processes-mode run: declared in the campaign as an external
controller, started by the user in its own process, driven through its parameters and lifecycle
by the bench.  It gives the same samples as the built-in IIR feedforward with the same filter."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from hdd_bench.bags.reader import read_run_bag
from hdd_bench.campaigns.campaign import run_campaign
from hdd_bench.run.build import build_run
from hdd_bench.run.direct import run_direct
from hdd_bench.run.graph.domain import claim_domain, release_domain

ROOT = Path(__file__).resolve().parents[1]
NODE = ROOT / "examples" / "foreign_node" / "foreign_iir_node.py"


def test_the_node_imports_nothing_of_ours():
    imports = [line.split()[1] for line in NODE.read_text().splitlines() if line.startswith(("import ", "from "))]
    assert imports and all(m.split(".")[0] in {"os", "rclpy", "geometry_msgs", "std_msgs"} for m in imports), imports


def test_a_foreign_node_gives_the_samples_of_the_equivalent_plugin(tmp_path, monkeypatch):
    reference = build_run("sine100", "iir", bench={"duration_s": 0.05, "settle_s": 0.0})
    b, a = reference.params["iir_ff"]["b"], reference.params["iir_ff"]["a"]
    direct = run_direct(reference, tmp_path / "direct" / reference.run_id)
    assert direct.status == "ok"
    campaign = tmp_path / "foreign.yaml"
    campaign.write_text(yaml.safe_dump({
        "campaign": "foreign",
        "external_controllers": {"foreign_iir": {
            "description": "IIR feedforward node written elsewhere", "command": "u_foreign",
            "inputs": [{"signal": "base_accel_meas", "lag": 0}], "parameters": {"b": list(b), "a": list(a)}}},
        "controller_sets": {"foreign": {"controllers": ["servo", "foreign_iir"]}},
        "runs": [{"profiles": ["sine100"], "controllers": ["foreign"], "bench": {"duration_s": 0.05, "settle_s": 0.0}}],
    }))
    # the user's node runs in the bench's domain: pick a free one, start the node there, then the bench
    domain = claim_domain(role="bench")
    release_domain(domain)
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    node = subprocess.Popen([sys.executable, str(NODE), "--ros-args", "-p", "use_sim_time:=true"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        time.sleep(1.0)
        summary = run_campaign(campaign, tmp_path / "graph", quiet=True, mode="processes")
    finally:
        os.killpg(node.pid, signal.SIGINT)
        log = node.communicate(timeout=15)[0].decode(errors="replace")
    run = summary["runs"]["sine100_foreign"]
    assert run["status"] == "ok", (run["status"], log)
    theirs = read_run_bag(tmp_path / "graph" / "sine100_foreign")
    ours = read_run_bag(direct.bag)
    assert theirs.config["controller_declarations"]["foreign_iir"]["external"] is True
    assert theirs.config["params"]["foreign_iir"]["b"] == list(b)
    assert np.any(ours.signals["u_iir"] != 0)
    np.testing.assert_array_equal(theirs.signals["u_foreign"], ours.signals["u_iir"])
    for name in set(ours.signals) - {"u_iir"}:
        np.testing.assert_array_equal(theirs.signals[name], ours.signals[name], err_msg=name)
    assert node.returncode == 0, log


def test_an_external_controller_outside_processes_mode_is_refused_before_anything_runs(tmp_path):
    import pytest

    from hdd_common.params import ConfigError
    campaign = tmp_path / "c.yaml"
    campaign.write_text("external_controllers:\n  ext: {inputs: [{signal: pes_adc}], command: u_ext}\n"
                        "controller_sets:\n  mine: {controllers: [servo, ext]}\n"
                        "runs:\n  - {profiles: [sine40], controllers: [mine]}\n")
    with pytest.raises(ConfigError, match="ext is an external node.*--mode processes"):
        run_campaign(campaign, tmp_path / "out", quiet=True, mode="direct")
    assert not (tmp_path / "out").exists()


def test_a_transition_asked_again_leaves_a_stock_lifecycle_node_alive(tmp_path, spin_node):
    """The bench asks again for a transition a node has not answered in 2 s.  A stock rclpy
    LifecycleNode whose configure outlasts that then finds the second CONFIGURE in a state with
    no such transition: asked by id, its executor raises and the process ends (ros2/rclpy#1209,
    seen when two benches started side by side); asked by label, it answers success=False and
    the bench goes on."""
    from lifecycle_msgs.msg import State, Transition
    from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn

    from hdd_bench.run.graph.runner import GraphRunner

    class SlowToConfigure(LifecycleNode):
        configured = 0

        def on_configure(self, state):
            time.sleep(2.5)
            self.configured += 1
            return TransitionCallbackReturn.SUCCESS

    with GraphRunner("processes", tmp_path) as runner:
        node, raised = spin_node(lambda ctx: SlowToConfigure("slow_user_node", context=ctx), runner.domain)
        runner.bench.transition("slow_user_node", Transition.TRANSITION_CONFIGURE, timeout=20.0)
        runner.bench.transition("slow_user_node", Transition.TRANSITION_ACTIVATE, timeout=20.0)
        assert runner.bench.state("slow_user_node") == State.PRIMARY_STATE_ACTIVE
        assert raised == [] and node.configured == 1
