"""``hdd-bench report DIR`` on any folder of run bags: one a script made through the Python API,
one ``hdd-bench run --out`` made, one of only a user's own controller sets; an empty folder and a
folder with a garbage bag refused or reported plainly.  The numbers in the report's tables are
checked against the bags' samples, with a sine fit of the test's own."""
import json
import re

import numpy as np
import pytest

from hdd_bench.api import Bench
from hdd_bench.bags.reader import read_run_bag
from hdd_bench.cli.commands import main

SHORT = {"duration_s": 0.05, "bench": {"settle_s": 0.0}}
# three dwells of at least 0.02 s and 2 cycles, 100 Hz to 1 kHz: 0.06 s of samples
STEPPED = {"shaker": {"profile.points": 3, "profile.dwell_s": 0.02, "profile.min_cycles": 2,
                      "profile.f_start_hz": 100.0, "profile.f_stop_hz": 1000.0}}


@pytest.fixture(scope="module")
def api_folder(tmp_path_factory):
    """Four short direct runs a launcher script makes: fb and servo + iir_ff on sine100 and on a
    shortened stepped sine."""
    out = tmp_path_factory.mktemp("api") / "mine"
    with Bench("direct", out) as bench:
        for controllers in ("fb", ["servo", "iir_ff"]):
            assert bench.run("sine100", controllers, **SHORT).ok
            assert bench.run("stepped", controllers, params=STEPPED, bench={"settle_s": 0.0}).ok
    return out


def amplitude_um(bag, f_hz: float) -> float:
    """0-to-peak PES at ``f_hz`` [um]: least squares of a sine, a cosine and a constant over every
    sample (the runs hold whole cycles and are analysed from t = 0)."""
    pes = bag.signal("pes")
    t = np.arange(pes.size) * bag.ts
    basis = np.column_stack([np.sin(2 * np.pi * f_hz * t), np.cos(2 * np.pi * f_hz * t), np.ones_like(t)])
    (a, b, _), *_ = np.linalg.lstsq(basis, pes, rcond=None)
    return float(np.hypot(a, b) * 1e6)


def table(md: str, section: str) -> dict[str, dict[str, str]]:
    """The first table after the ``### <section>`` heading, as {run: {column: cell}}."""
    body = md[md.index(f"\n### {section}\n"):]
    rows = [ln for ln in body.split("\n\n| ", 1)[1].split("\n\n", 1)[0].splitlines()]
    cols = [c.strip() for c in ("| " + rows[0]).strip("|").split(" | ")]
    out = {}
    for ln in rows[2:]:
        cells = [c.strip() for c in ln.strip().strip("|").split(" | ")]
        out[cells[0]] = dict(zip(cols, cells))
    return out


def test_a_folder_the_api_made_is_reported_from_its_bags(api_folder, capsys):
    assert main(["report", str(api_folder)]) == 0
    assert capsys.readouterr().out.strip() == str(api_folder / "report.md")
    summary = json.loads((api_folder / "summary.json").read_text())
    assert summary["campaign"] == "mine" and summary["built_by"] == "hdd-bench report" and summary["bags"] == 4
    assert "from the 4 bag(s)" in summary["description"]
    md = (api_folder / "report.md").read_text()
    for profile in ("sine100", "stepped"):
        png = api_folder / "figures" / f"profile_{profile}.png"
        assert png.read_bytes()[:4] == b"\x89PNG" and f"](figures/profile_{profile}.png)" in md
    # the stepped figure has the frequency-response panels under the traces: taller than the sine's
    import matplotlib.image
    heights = {p: matplotlib.image.imread(api_folder / "figures" / f"profile_{p}.png").shape[0]
               for p in ("sine100", "stepped")}
    assert heights["stepped"] > 1.5 * heights["sine100"]

    sine = table(md, "sine100")
    bags = {rid: read_run_bag(api_folder / rid) for rid in ("sine100_fb", "sine100_servo+iir_ff")}
    fb, ff = (amplitude_um(bags[r], 100.0) for r in bags)
    row = sine["sine100_servo+iir_ff"]
    assert float(row["reduction vs fb"].rstrip(" %")) == pytest.approx(100 * (1 - ff / fb), abs=0.1)
    assert float(row["PES amplitude [um]"]) == pytest.approx(ff, abs=1e-3)
    assert row["against"] == "sine100_fb" and row["controllers"] == "servo + iir_ff" and row["status"] == "ok"
    assert sine["sine100_fb"]["reduction vs fb"] == "-"
    for rid, bag in bags.items():
        recorded = bag.status["wall_s"]
        assert recorded > 0 and float(sine[rid]["wall [s]"]) == pytest.approx(recorded, abs=5e-4)
    total = sum(read_run_bag(p).status["wall_s"] for p in api_folder.iterdir() if (p / "metadata.yaml").exists())
    shown = float(re.search(r"Wall time: runs (\d+\.\d+) s in all \(from their bags\)", md).group(1))
    assert shown == pytest.approx(total, abs=0.006) and shown > 0

    stepped = table(md, "stepped")
    assert set(stepped) == {"stepped_fb", "stepped_servo+iir_ff"}
    assert stepped["stepped_servo+iir_ff"]["against"] == "stepped_fb"
    assert stepped["stepped_fb"]["grid points"] == "3"
    # the reduction is the geometric mean of the response ratio over the grid, from summary.json's responses
    runs = summary["runs"]
    ratio = np.asarray(runs["stepped_servo+iir_ff"]["pes_per_g_um"]) / np.asarray(runs["stepped_fb"]["pes_per_g_um"])
    assert float(stepped["stepped_servo+iir_ff"]["reduction vs fb"].rstrip(" %")) == \
        pytest.approx(100 * (1 - np.exp(np.mean(np.log(ratio)))), abs=0.05)

    html = (api_folder / "report.html").read_text()
    assert 'src="figures/profile_stepped.png"' in html and 'id="stepped"' in html and 'id="runs-by-profile"' in html


def test_a_folder_hdd_bench_run_made_is_reported_and_its_header_follows_the_bags(tmp_path, capsys):
    out = tmp_path / "runs"
    args = ["--duration", "0.05", "--set", "bench.settle_s=0", "--out", str(out)]
    assert main(["run", "--profile", "sine100", *args]) == 0
    assert main(["report", str(out)]) == 0
    assert json.loads((out / "summary.json").read_text())["bags"] == 1
    assert main(["run", "--profile", "sine100", "--controllers", "servo+iir_ff", *args]) == 0
    assert main(["report", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["bags"] == 2 and "from the 2 bag(s)" in summary["description"]
    red = summary["runs"]["sine100_servo+iir_ff"]
    assert red["reduction_against"] == "sine100_fb" and red["reduction_pct"] > 0
    assert (out / "figures" / "profile_sine100.png").exists()


def test_a_folder_of_only_user_runs_gets_their_sections_and_no_paper_chapter(api_folder, tmp_path):
    out = tmp_path / "user"
    sets = {"controller_sets": {"myff": {"controllers": ["servo", "iir_ff"], "description": "my feedforward"}}}
    with Bench("direct", out, campaign=sets) as bench:
        assert bench.run("sine100", "fb", run_id="baseline", **SHORT).ok     # a script's own run id
        assert bench.run("sine100", ["servo", "iir_ff"], **SHORT).ok
        assert bench.run("sine100", "myff", **SHORT).ok
    assert main(["report", str(out)]) == 0
    md = (out / "report.md").read_text()
    assert "Paper against bench" not in md and "Table 6.1" not in md and "## Reduction against" not in md
    assert not (out / "studies.json").exists()
    sine = table(md, "sine100")
    assert list(sine) == ["baseline", "sine100_myff", "sine100_servo+iir_ff"]
    fb = amplitude_um(read_run_bag(out / "baseline"), 100.0)
    for rid in ("sine100_myff", "sine100_servo+iir_ff"):
        # no sine100_fb here: the profile's one feedback-only run is the reference, and the table says so
        assert sine[rid]["against"] == "baseline (the profile's only fb run)"
        ff = amplitude_um(read_run_bag(out / rid), 100.0)
        assert float(sine[rid]["reduction vs fb"].rstrip(" %")) == pytest.approx(100 * (1 - ff / fb), abs=0.1)
    assert (out / "figures" / "profile_sine100.png").exists()


def test_an_empty_folder_is_refused_saying_what_a_bag_folder_is(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "notes.txt").write_text("no bags here\n")
    for folder in (empty, tmp_path / "absent"):
        assert main(["report", str(folder)]) == 2
        err = capsys.readouterr().err
        assert "Traceback" not in err and str(folder) in err and "metadata.yaml" in err and ".mcap" in err, err
    assert not (empty / "summary.json").exists()


def test_a_garbage_bag_is_listed_as_refused_and_the_rest_reported(api_folder, tmp_path, capsys):
    import shutil
    out = tmp_path / "mixed"
    out.mkdir()
    shutil.copytree(api_folder / "sine100_fb", out / "sine100_fb")
    junk = out / "junk"
    junk.mkdir()
    (junk / "metadata.yaml").write_text("not: a bag\n")
    (junk / "junk.mcap").write_bytes(b"\x00garbage")
    assert main(["report", str(out)]) == 0
    err = capsys.readouterr().err
    assert "Traceback" not in err and "refused junk: failed: unreadable bag" in err, err
    md = (out / "report.md").read_text()
    assert "2 runs, 1 ok, 1 failed (1 of them bags that could not be read)" in md
    assert "| junk | failed: unreadable bag: " in md and "### sine100" in md
    # a folder holding the garbage bag alone: reported, and it says why there is nothing to compare
    shutil.rmtree(out / "sine100_fb")
    assert main(["report", str(out)]) == 0
    md = (out / "report.md").read_text()
    assert "No run finished ok" in md and "| junk | failed: unreadable bag: " in md
