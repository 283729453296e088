"""Builds taken in stages (hdd_bench.run.stages): every live build's next stage in turn, a build
that raises ends alone, each build's time is its own; a run's build names its stages in order and
gives the run build_run gives."""
import time

import pytest

from hdd_bench.run import StagedBuild, build_run, build_stages, run_stages, run_together
from hdd_common.params import ConfigError


def toy(name, stages, log, fail_at=None, nap_s=0.0):
    for stage in stages:
        log.append((name, stage))
        if stage == fail_at:
            raise ValueError(f"{name} failed in {stage}")
        time.sleep(nap_s)
        yield stage
    log.append((name, "end"))
    return name.upper()


def test_each_stage_of_every_build_runs_before_the_next_stage_of_any():
    log = []
    builds = run_together([toy("a", ["s1", "s2"], log), toy("b", ["s1", "s2", "s3"], log),
                           toy("c", ["s1"], log, fail_at="s1")])
    assert log == [("a", "s1"), ("b", "s1"), ("c", "s1"),
                   ("a", "s2"), ("b", "s2"),
                   ("a", "end"), ("b", "s3"),
                   ("b", "end")]
    assert [b.value for b in builds] == ["A", "B", None]
    assert isinstance(builds[2].error, ValueError) and builds[0].error is None is builds[1].error


def test_a_build_is_timed_by_its_own_stages_only():
    # b sleeps 30 ms in each of its first two steps, a not at all: taken together, a's time does
    # not hold b's naps (it would be 60 ms or more if it did)
    log = []
    a, b = run_together([toy("a", ["x", "y"], log), toy("b", ["x", "y"], log, nap_s=0.03)])
    assert a.times.wall_s < 0.06 <= b.times.wall_s
    # a step's time goes to the stage the build named before it (the first step's: "build")
    assert set(b.times.stages) == {"build", "x", "y"} and b.times.stages["build"] >= 0.03 <= b.times.stages["x"]
    assert abs(sum(b.times.stages.values()) - b.times.wall_s) < 1e-9


def test_run_stages_returns_the_result_or_raises_the_error():
    assert run_stages(toy("a", ["s"], [])) == "A"
    with pytest.raises(ValueError, match="a failed in s"):
        run_stages(toy("a", ["s"], [], fail_at="s"))


def test_a_runs_build_names_its_stages_and_is_build_run():
    staged = StagedBuild(build_stages("random", "dobrobust", bench={"duration_s": 0.05, "settle_s": 0.01}))
    names = []
    while not staged.done:
        names.append(staged.stage)
        staged.step()
    assert names == ["build", "build", "stability", "design", "stability"]
    assert staged.value.to_json() == build_run("random", "dobrobust", bench={"duration_s": 0.05, "settle_s": 0.01}).to_json()
    assert staged.times.stages["design"] > 0 and staged.times.stages["stability"] > 0


def test_a_refused_build_ends_with_its_refusal_and_the_others_build():
    good, bad = run_together([build_stages("random", "fb", bench={"duration_s": 0.05, "settle_s": 0.01}),
                              build_stages("nope", "fb")])
    assert good.error is None and good.value.controller_set == "fb"
    assert isinstance(bad.error, ConfigError) and "profile 'nope' is not a named profile" in str(bad.error)
