"""The runs of one controller set on a scoring suite (:mod:`hdd_bench.plans.score_suite`): every
suite profile on the nominal drive and on each drawn drive, built (validated, designed, checked
for stability) before any of them runs.

The rules, in docs/scoring.md's words:

- **One design, every drive.**  Each controller's design hook runs on the nominal drive, once per
  profile; every drawn drive gets those designed values (a fixed controller is designed once and
  shipped), and the bench's stability check before the run then judges that design on the drawn
  drive.  A hook given its own values back designs the same numbers (docs/writing-a-controller.md),
  so it runs again unchanged.
- **The FxLMS trains on each drive.**  A set whose frozen FxLMS loads trained weights
  (``weights_from_run``) first trains the set that run names (``fxlmsad``) on each drive for the
  suite's training time; its final weights are that drive's, and its secondary path and step size
  are designed on that drive, as an adaptive filter's are.
- **The baseline is the suite's own.**  Feedback only, without the command line's values, on the
  same profiles and drives.

Run ids are ``<suite profile>_<set>@<drive>``: ``random_ch4_dob@nominal``, ``sine40_servo+peak_filter@d007``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from hdd_bench.core import Catalogue, ControllerSet, RunConfig, parse_run_id, resolve_controllers, run_id_of
from hdd_bench.plans import draw_drive
from hdd_bench.run import build_run
from hdd_common.params import ConfigError

NOMINAL = "nominal"


def drive_tags(suite) -> list[str]:
    """The nominal drive, then the drawn ones, ``d000``, ``d001``, ..."""
    return [NOMINAL] + [f"d{i:03d}" for i in range(suite.population.drives)]


def drive_layers(suite, tag: str) -> list[tuple[str, dict]]:
    """The drawn values of drive ``tag`` as a parameter layer (none for the nominal drive)."""
    if tag == NOMINAL:
        return []
    return [(f"{suite.path.name}: drawn drive {tag}", draw_drive(suite.population, int(tag[1:])))]


@dataclass
class ScoredSet:
    """A controller set as the command line names it, with the command line's parameter layers."""

    label: str                                  # fb, dob, servo+peak_filter
    cset: ControllerSet
    layers: list = field(default_factory=list)  # [(where, {node: values})]: --params, --set
    training_set: str | None = None             # the set a frozen FxLMS trains with (fxlmsad), or None

    @classmethod
    def resolve(cls, label: str, catalogue: Catalogue, layers=()) -> "ScoredSet":
        """The set named ``label`` (a set's name or controllers joined by ``+``), checked."""
        named = resolve_controllers(label, catalogue, "score")
        cset = catalogue.get(named) if isinstance(named, str) else \
            catalogue.unnamed_set(named, "an ad-hoc set: controllers joined by '+'")
        training = None
        if cset.weights_from_run:
            training = parse_run_id(cset.weights_from_run).controller_set
            catalogue.get(training, f"controller set {cset.name}: weights_from_run")
        return cls(label, cset, list(layers), training)

    @property
    def trained(self) -> tuple[str, ...]:
        """The controllers whose values are the drive's own (trained), not the nominal design's."""
        return ("fxlms_ff",) if self.training_set else ()


class Planner:
    """Builds the runs of sets on one suite, with one catalogue."""

    def __init__(self, suite, catalogue: Catalogue):
        self.suite, self.catalogue = suite, catalogue

    def training_run(self, sset: ScoredSet, tag: str) -> RunConfig:
        """The FxLMS training run of drive ``tag`` (the set ``sset.training_set``, adapting)."""
        s = self.suite
        p = s.training["profile"]
        return build_run(p, sset.training_set, drive=s.drive, layers=drive_layers(s, tag) + sset.layers,
                         bench={**s.bench, "duration_s": s.training["duration_s"]},
                         run_id=run_id_of(p, sset.training_set, tag), catalogue=self.catalogue,
                         weights_loader=lambda ref: None)

    def run(self, sset: ScoredSet, profile: str, tag: str, designs: dict | None = None,
            weights: dict | None = None, bench: dict | None = None, run_id: str | None = None) -> RunConfig:
        """One scored run: ``profile`` (a suite profile's name) on drive ``tag``.

        ``designs``: ``{controller: values}`` designed on the nominal drive; ``weights``:
        ``{training run id: final weights}``; ``bench``: values over the profile's own."""
        s = self.suite
        sp = s.profiles[profile]
        layers = sp.layers() + drive_layers(s, tag) + sset.layers
        if designs:
            layers.append((f"{s.path.name}: the design of the nominal drive ({profile})", designs))
        if sset.training_set:
            ref = run_id_of(s.training["profile"], sset.training_set, tag)
            layers.append((f"{s.path.name}: the FxLMS trained on drive {tag}", {"fxlms_ff": {"weights_from": ref}}))
        rid = run_id or run_id_of(profile, sset.label, tag)
        return build_run(sp.profile, sset.cset, drive=s.drive, layers=layers, bench={**s.bench_of(sp), **(bench or {})},
                         run_id=rid, catalogue=self.catalogue,
                         weights_loader=lambda ref: None if weights is None else weights.get(ref))

    def designs_of(self, sset: ScoredSet, cfg: RunConfig) -> dict:
        """What the design hooks wrote on the nominal drive, for the drawn drives: every parameter
        of each controller with a design hook, but the trained ones' and the sample time."""
        return {name: {k: v for k, v in cfg.params[name].items() if k != "sample_time_s"}
                for name, spec in cfg.specs.items() if spec.design is not None and name not in sset.trained}


def refused(cfg_or_reason) -> dict:
    """A run that did not run, as a result entry."""
    return {"status": f"failed: not run: {cfg_or_reason}", "metrics": None, "off_track": None}


def try_build(build, *args, **kwargs):
    """``(RunConfig, None)``, or ``(None, reason)`` when the bench refuses the run."""
    try:
        return build(*args, **kwargs), None
    except ConfigError as exc:
        return None, str(exc)
