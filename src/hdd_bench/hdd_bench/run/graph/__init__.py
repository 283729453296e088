"""The node-graph modes: their error, node processes, the recorder, the bench node, the runner, ROS domains.

Each name is loaded from its module on first use, so importing the layer costs nothing.
"""
from hdd_bench._exports import lazy_exports

_EXPORTS = {
    "DomainError": "domain",
    "claim_domain": "domain",
    "domain_from_env": "domain",
    "install_stop_signals": "domain",
    "release_domain": "domain",
    "GraphError": "errors",
    "GraphRunner": "runner",
    "die_with_parent": "processes",
    "processes_cpu_s": "processes",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
