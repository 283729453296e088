"""Run ids: ``<profile>_<controller set>``, with ``@<tag>`` when a campaign entry carries a tag
(``sine40_fb``, ``random_band_dob@literal``).  Formatted and taken apart only here."""
from __future__ import annotations

from dataclasses import dataclass

from hdd_shaker.schema import PROFILES


@dataclass(frozen=True)
class RunId:
    profile: str
    controller_set: str
    tag: str = ""

    def __str__(self) -> str:
        return run_id_of(self.profile, self.controller_set, self.tag)


def run_id_of(profile: str, controller_set: str, tag: str | None = None) -> str:
    return f"{profile}_{controller_set}" + (f"@{tag}" if tag else "")


def tag_of(run_id: str) -> str:
    return run_id.split("@", 1)[1] if "@" in run_id else ""


def parse_run_id(run_id: str, profile: str | None = None) -> RunId:
    """Take a run id apart; the profile is the longest named profile it starts with (profile names
    contain underscores, e.g. ``random_band``), unless ``profile`` is known."""
    head, tag = (run_id.split("@", 1) + [""])[:2]
    if profile is None:
        candidates = [p for p in PROFILES if head.startswith(p + "_")]
        if not candidates:
            raise ValueError(f"run id {run_id!r} does not start with a named profile and '_'")
        profile = max(candidates, key=len)
    return RunId(profile, head[len(profile) + 1:], tag)


def fb_run_id(run_id: str, profile: str) -> str:
    """The feedback-only run a run is compared with: same profile, same tag."""
    return run_id_of(profile, "fb", tag_of(run_id))
