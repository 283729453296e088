"""The bench's lifecycle and parameter calls reach a node's fresh process.

A killed node process stays in every participant's discovery until its lease runs out, so its
dead servers keep a client's ``wait_for_service`` satisfied, and a request sent before the fresh
process's servers are matched is lost for good (service requests are volatile): before the fix a
restarted node took 1-7 asks, 2 s apart, and in CI more than 30 s.  The bench now waits for the
fresh process's own servers before its first call (``BenchNode.expect_fresh``)."""
import signal
import threading
import time

import pytest


def _answered(client, request, wait_s: float):
    """The answer to one request, sent once, or None after ``wait_s`` [s] (a deadline, not a measure)."""
    fut = client.call_async(request)
    done = threading.Event()
    fut.add_done_callback(lambda _f: done.set())
    done.wait(wait_s)
    if not fut.done():
        client.remove_pending_request(fut)
        return None
    return fut.result()


def test_a_killed_nodes_fresh_process_gets_the_first_request_sent_to_it(tmp_path):
    from lifecycle_msgs.msg import State
    from lifecycle_msgs.srv import GetState

    from hdd_bench.run.graph.runner import GraphRunner
    with GraphRunner("processes", tmp_path / "logs") as graph:
        graph.ensure_nodes(["drive_plant"])
        assert graph.bench.state("drive_plant", timeout=120.0) == State.PRIMARY_STATE_UNCONFIGURED
        dead = graph.bench._server_endpoints("drive_plant")
        graph.procs.procs["drive_plant"].send_signal(signal.SIGKILL)
        graph.procs.procs["drive_plant"].wait()
        # the cause: the dead process's servers are still in the graph
        assert dead and dead <= graph.bench._server_endpoints("drive_plant")
        graph.ensure_nodes(["drive_plant"])
        graph.bench._await_fresh("drive_plant", time.monotonic() + 120.0)
        assert not graph.bench._server_endpoints("drive_plant") <= dead      # the fresh process's own servers
        client = graph.bench.create_client(GetState, "/drive_plant/get_state")
        assert client.wait_for_service(timeout_sec=60.0)
        # one request, never repeated: it reaches the fresh process (a sample written before both
        # sides have matched arrives with the writer's next heartbeat, a few seconds later)
        answer = _answered(client, GetState.Request(), wait_s=60.0)
        assert answer is not None and answer.current_state.id == State.PRIMARY_STATE_UNCONFIGURED


def test_a_node_whose_process_never_comes_up_is_named_with_what_is_missing(tmp_path, monkeypatch):
    from hdd_bench.run.graph.errors import GraphError
    from hdd_bench.run.graph.runner import GraphRunner
    with GraphRunner("processes", tmp_path / "logs") as graph:
        monkeypatch.setattr("hdd_bench.run.graph.processes.node_command", lambda name, spec=None: ["sleep", "600"])
        graph.ensure_nodes(["drive_plant"])
        with pytest.raises(GraphError, match=r"/drive_plant: its new process's services are not in the graph.*"
                                             r"missing: change_state publisher"):
            graph.bench.state("drive_plant", timeout=1.0)
