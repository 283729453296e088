"""Ad-hoc controller sets: ``--controllers servo+iir_ff`` (or a list through the API) runs those
controllers with their defaults, as a named set of the same controllers does, and names that are
neither a set nor controllers are refused with the known ones listed."""
import subprocess
import sys

import numpy as np
import pytest

from hdd_bench.api import Bench, read_run
from hdd_bench.core import Catalogue, resolve_controllers
from hdd_bench.run import build_run
from hdd_common.params import ConfigError


def bench(*args):
    return subprocess.run([sys.executable, "-m", "hdd_bench.cli", *args], capture_output=True, text=True, timeout=600)


def test_a_plus_joined_set_runs_as_the_named_set_of_the_same_controllers(tmp_path):
    r = bench("run", "--profile", "sine100", "--controllers", "servo+iir_ff", "--duration", "0.05",
              "--set", "bench.settle_s=0", "--out", str(tmp_path / "cli"))
    assert r.returncode == 0, r.stderr
    bag = tmp_path / "cli" / "sine100_servo+iir_ff"
    assert (bag / "metadata.yaml").exists() and str(bag) in r.stdout
    adhoc = read_run(bag)
    assert adhoc.controllers == ("servo", "iir_ff") and adhoc.config["controller_set"] == "servo+iir_ff"
    # config/controller_sets.yaml's iir is [servo, iir_ff] and sets no parameters: the same run
    named = read_run(Bench("direct", tmp_path / "api").run("sine100", "iir", duration_s=0.05,
                                                            bench={"settle_s": 0.0}).bag)
    assert set(adhoc.signals) == set(named.signals) and "u_iir" in adhoc
    for sig in named.signals:
        np.testing.assert_array_equal(adhoc[sig], named[sig], err_msg=sig)


def test_an_unknown_name_is_refused_with_exit_2_naming_it(tmp_path):
    for given, named in (("servo+nope", "unknown controller(s) nope"), ("nope", "controller set 'nope' unknown")):
        r = bench("run", "--profile", "sine100", "--controllers", given, "--duration", "0.05", "--out", str(tmp_path))
        assert r.returncode == 2, r.stderr
        assert "--controllers: " in r.stderr and named in r.stderr and "Traceback" not in r.stderr
        assert "known sets: fb, iir" in r.stderr and "iir_ff" in r.stderr        # the sets and the controllers
    assert not list(tmp_path.iterdir())


@pytest.fixture(scope="module")
def catalogue():
    return Catalogue.load()


def test_a_name_or_controllers_joined_by_plus_or_a_list(catalogue):
    assert resolve_controllers("fb", catalogue) == "fb"
    assert resolve_controllers("servo+iir_ff", catalogue) == ["servo", "iir_ff"]
    assert resolve_controllers(" servo + disturbance_observer", catalogue) == ["servo", "disturbance_observer"]
    assert resolve_controllers(("servo", "iir_ff"), catalogue) == ["servo", "iir_ff"]
    # build_run (and so Bench.run) takes the joined form as well: the run id names the controllers
    cfg = build_run("sine100", "servo+iir_ff", bench={"duration_s": 0.05, "settle_s": 0.0}, catalogue=catalogue)
    assert cfg.run_id == "sine100_servo+iir_ff" and cfg.controllers == ("servo", "iir_ff")


@pytest.mark.parametrize("given, words", [
    ("iir_ff", "'iir_ff' is a controller, not a controller set: run it as servo+iir_ff"),
    ("iir_ff+fxlms_ff", "controllers 'iir_ff+fxlms_ff': every run needs servo"),
    ("servo+servo", "a controller is listed twice"),
    ("servo++iir_ff", "an empty one between two '+'"),
    ("servo+iir", "unknown controller(s) iir (iir: a set, not a controller)"),
    ("servo+iirff", "unknown controller(s) iirff (did you mean iir_ff?)"),
    ("dbo", "controller set 'dbo' unknown (did you mean dob?)"),
    (["servo", 3], "expected controller names"),
])
def test_what_is_neither_is_refused_naming_the_known_sets(catalogue, given, words):
    with pytest.raises(ConfigError) as err:
        resolve_controllers(given, catalogue, "--controllers")
    text = str(err.value)
    assert text.startswith("--controllers: ") and words in text, text
    assert "known sets: fb, iir" in text
