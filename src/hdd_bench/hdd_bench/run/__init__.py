"""Running one run: building its configuration, the direct mode, the graph modes, sessions, replay.

Each name is loaded from its module on first use, so importing the layer costs nothing.
"""
from hdd_bench._exports import lazy_exports

_EXPORTS = {
    "build_run": "build",
    "build_stages": "build",
    "check_controller_cores": "build",
    "drive_file": "build",
    "load_param_file": "build",
    "load_weights_from_bag": "build",
    "loop_verdict": "build",
    "impulse_counts": "design",
    "Cores": "direct",
    "DIRECT_BLOCK": "direct",
    "DirectRun": "direct",
    "FixedBlocks": "direct",
    "next_block": "direct",
    "run_direct": "direct",
    "simulate_block": "direct",
    "simulate": "offline",
    "ImpulseCheck": "stability",
    "PoleCheck": "stability",
    "impulse_check": "stability",
    "linear_loop_decays": "stability",
    "pole_check": "stability",
    "StagedBuild": "stages",
    "run_stages": "stages",
    "run_together": "stages",
    "LiveServer": "live",
    "serve_bag": "live",
    "ReplayIncomplete": "replay",
    "ReplayRefused": "replay",
    "replay_bag": "replay",
    "Bench": "session",
    "NodeSet": "session",
    "RunOutcome": "session",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
