"""Campaigns and populations: many runs, their summaries.

Each name is loaded from its module on first use, so importing the layer costs nothing.
"""
from hdd_bench._exports import lazy_exports

_EXPORTS = {
    "Progress": "campaign",
    "duration_text": "campaign",
    "not_run_bag": "campaign",
    "plan_resume": "campaign",
    "resolve_weights": "campaign",
    "run_campaign": "campaign",
    "runs_to_run": "campaign",
    "summarize": "campaign",
    "write_atomically": "campaign",
    "FolderReport": "folder",
    "folder_header": "folder",
    "report_folder": "folder",
    "PopulationProgress": "population",
    "run_population": "population",
    "execute": "population.cluster",
    "local_cluster": "population.cluster",
    "task_groups": "population.cluster",
    "worker_deaths": "population.deaths",
    "off_track": "population.statistics",
    "population_statistics": "population.statistics",
    "summarize_population": "population.statistics",
    "run_summary": "population.tasks",
    "run_task": "population.tasks",
    "run_tasks": "population.store_tasks",
    "SCORECARD_SCHEMA": "score.card",
    "compared_part": "score.card",
    "scorecard_digest": "score.card",
    "score_sets": "score.engine",
    "check_mergeable": "score.leaderboard",
    "merge_scorecards": "score.leaderboard",
    "read_scorecards": "score.leaderboard",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
