"""Scorecards merged into one ranked table: pure functions over scorecard dicts (made here or on
other machines), and the reading of scorecard files.

Rules (docs/scoring.md): scorecards of different suites (name, version or content hash) are
refused; a scorecard whose digest does not match its content (edited after scoring) is refused;
the same scorecard twice (one digest) counts once.  Closed scorecards and open ones (a plant,
profile or bench value changed) are ranked apart.  In each, the sets ranked by their score come
first, lowest score first; then those the yield gate or a failed nominal run leaves unranked, by
yield, then score.
"""
from __future__ import annotations

import json
from pathlib import Path

from hdd_bench.campaigns.score.card import SCORECARD_SCHEMA, scorecard_digest
from hdd_common.params import ConfigError

SUFFIX = ".scorecard.json"


def read_scorecards(paths: list[Path]) -> list[tuple[str, dict]]:
    """``(source, scorecard)`` of every ``*.scorecard.json`` in each folder of ``paths`` (or each
    file), in name order; a file that is not a scorecard is refused, named."""
    found = []
    for path in map(Path, paths):
        if path.is_dir():
            files = sorted(path.glob(f"*{SUFFIX}"))
            if not files:
                raise ConfigError(f"{path}: no scorecard here (*{SUFFIX}); give the --out folder of `hdd-bench score`")
        elif path.is_file():
            files = [path]
        else:
            raise ConfigError(f"{path}: no such folder or file; give the --out folder of `hdd-bench score`")
        for f in files:
            try:
                card = json.loads(f.read_text())
            except (OSError, ValueError) as exc:
                raise ConfigError(f"{f}: not a scorecard ({exc}); give a {SUFFIX} file `hdd-bench score` wrote") from None
            if not isinstance(card, dict) or card.get("schema") != SCORECARD_SCHEMA:
                raise ConfigError(f"{f}: not a scorecard of schema {SCORECARD_SCHEMA} (schema "
                                  f"{card.get('schema') if isinstance(card, dict) else None!r}); score the set again "
                                  "with this bench")
            found.append((str(f), card))
    return found


def _suite_text(card: dict) -> str:
    s = card["suite"]
    return f"{s['name']} v{s['version']} ({s['hash'][:19]})"


def check_mergeable(cards: list[tuple[str, dict]]) -> None:
    """Refuse scorecards of different suites, and a scorecard edited after scoring."""
    if not cards:
        raise ConfigError("leaderboard: no scorecard to merge")
    for source, card in cards:
        if scorecard_digest(card) != card.get("digest"):
            raise ConfigError(f"{source}: its digest does not match its content (edited after scoring?); score the "
                              "set again")
    first_source, first = cards[0]
    key = (first["suite"]["name"], first["suite"]["version"])
    for source, card in cards[1:]:
        s = card["suite"]
        if (s["name"], s["version"]) != key:
            raise ConfigError(f"leaderboard: scorecards of different suite versions cannot be merged: {first_source} "
                              f"is {_suite_text(first)}, {source} is {_suite_text(card)}; score the sets again on "
                              "one suite (hdd-bench score --suite FILE)")
        if s["hash"] != first["suite"]["hash"]:
            raise ConfigError(f"leaderboard: {first_source} and {source} are both suite {s['name']} v{s['version']} "
                              f"but of different content ({first['suite']['hash'][:19]} vs {s['hash'][:19]}): one "
                              "was scored on an edited suite file; score them again on the same file")


def _order(entry: dict) -> tuple:
    """Ranked sets by score (lowest first), then the unranked by yield (highest first), then score."""
    score = entry["score"]
    value = score["value"] if score["value"] is not None else float("inf")
    y = score["yield"] if score["yield"] is not None else -1.0
    return (0, value, entry["set"], entry["digest"]) if score["ranked"] else (1, -y, value, entry["set"], entry["digest"])


def merge_scorecards(cards: list[tuple[str, dict]]) -> dict:
    """One leaderboard from ``(source, scorecard)`` pairs (:func:`check_mergeable` first).

    Returns ``{"suite", "closed", "open", "cards", "notes"}``: ``closed`` and ``open`` are the
    ranked entries (``rank`` counts the ranked ones only; an unranked entry's is None), ``cards``
    the scorecards by their entry's ``key``, ``notes`` what a reader should know (duplicates,
    baselines or package versions that differ between machines)."""
    check_mergeable(cards)
    notes, seen, entries, by_key = [], {}, [], {}
    for source, card in cards:
        d = card["digest"]
        if d in seen:
            notes.append(f"{source} is the same scorecard as {seen[d]} (digest {d[:19]}): counted once")
            continue
        seen[d] = source
        key = f"{card['set']['name']}#{d[7:15]}"
        by_key[key] = card
        entries.append({"key": key, "set": card["set"]["name"], "source": source, "digest": d,
                        "open": card["open"]["open"], "score": card["score"],
                        "controllers": card["set"]["controllers"]})
    names = [e["set"] for e in entries]
    for name in sorted({n for n in names if names.count(n) > 1}):
        notes.append(f"{name} appears with different scorecards (different parameters, or machines that disagree): "
                     "each is listed with its digest")
    baselines = {card["suite"].get("baseline_hash") for card in by_key.values()}
    if len(baselines) > 1:
        notes.append("the suite's feedback-only runs were configured differently on some machines (baseline hashes "
                     f"{', '.join(sorted(str(b) for b in baselines))}): another bench version or drive file")
    versions = {json.dumps((card.get("provenance") or {}).get("packages"), sort_keys=True) for card in by_key.values()}
    if len(versions) > 1:
        notes.append("the scorecards were made with different package versions (each card's provenance lists them)")
    out = {"suite": cards[0][1]["suite"], "closed": [], "open": [], "cards": by_key, "notes": notes}
    for side in ("closed", "open"):
        ranked = sorted((e for e in entries if e["open"] == (side == "open")), key=_order)
        n = 0
        for e in ranked:
            if e["score"]["ranked"]:
                n += 1
            out[side].append({**e, "rank": n if e["score"]["ranked"] else None})
    return out
