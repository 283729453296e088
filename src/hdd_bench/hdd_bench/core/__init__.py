"""Configuration: the bench's parameter schema and modes, the config files, a run's configuration,
run ids, controller sets.

Each name is loaded from its module on first use, so importing the layer costs nothing.
"""
from hdd_bench._exports import lazy_exports

_EXPORTS = {
    "BASE_SCHEMAS": "bench_schema",
    "BENCH": "bench_schema",
    "CHUNK_COMPRESSIONS": "bench_schema",
    "MODES": "bench_schema",
    "all_schemas": "bench_schema",
    "Catalogue": "controller_sets",
    "ControllerSet": "controller_sets",
    "builtin_sets": "controller_sets",
    "did_you_mean": "controller_sets",
    "parse_sets": "controller_sets",
    "resolve_controllers": "controller_sets",
    "YamlLoader": "files",
    "campaign_file": "files",
    "config_dir": "files",
    "load_yaml": "files",
    "locate_config": "files",
    "RunId": "run_ids",
    "fb_run_id": "run_ids",
    "parse_run_id": "run_ids",
    "run_id_of": "run_ids",
    "sweep_point": "run_ids",
    "sweep_value_text": "run_ids",
    "sweep_values": "run_ids",
    "tag_of": "run_ids",
    "BASE_NODES": "runconfig",
    "RunConfig": "runconfig",
    "config_hash": "runconfig",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
