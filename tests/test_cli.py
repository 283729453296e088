"""The command line as a user calls it: output, files, and plain errors (no tracebacks)."""
import json
import subprocess
import sys

import numpy as np
import pytest


def bench(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "hdd_bench.cli", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=600)


def test_loop_json(tmp_path):
    png = tmp_path / "bode.png"
    r = bench("loop", "--json", "--plot", str(png))
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert {"crossover_hz", "gain_margin_db", "phase_margin_deg", "interpretation"} <= set(out)
    assert out["interpretation"]["actuator.reading"] == "rigid_once"
    assert 400 < out["crossover_hz"] < 900 and out["phase_margin_deg"] > 0 and out["gain_margin_db"] > 0
    assert png.stat().st_size > 10_000


def test_loop_literal_reading_matches_the_independent_check(tmp_path):
    """The printed model (rigid body counted twice, servo gain 1): an independent re-derivation of
    this reading found about 607 Hz, 21 deg and 3.3 dB; the default reading differs from it."""
    lit = json.loads(bench("loop", "--json", "--drive", "literal", "--plot", str(tmp_path / "b.png")).stdout)
    assert lit["interpretation"]["actuator.reading"] == "literal" and lit["interpretation"]["servo.gain_scale"] == 1.0
    assert lit["crossover_hz"] == pytest.approx(607.0, rel=0.02)
    assert lit["phase_margin_deg"] == pytest.approx(21.0, abs=1.0)
    assert lit["gain_margin_db"] == pytest.approx(3.3, abs=0.3)
    default = json.loads(bench("loop", "--json", "--plot", str(tmp_path / "a.png")).stdout)
    assert default["interpretation"]["actuator.reading"] == "rigid_once"
    assert default["crossover_hz"] != lit["crossover_hz"]


def test_a_reader_that_stops_early_ends_the_listing_quietly():
    """``hdd-bench controllers | head -1``: the pipe closes under the listing; no traceback."""
    proc = subprocess.Popen([sys.executable, "-m", "hdd_bench.cli", "controllers"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    proc.stdout.close()           # before the listing is written (the process is still importing)
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141 and "Traceback" not in err, err


def test_run_writes_a_bag_and_prints_pes(tmp_path):
    r = bench("run", "--profile", "sine100", "--controllers", "fb", "--duration", "0.3", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "PES amplitude at 100 Hz" in r.stdout and "um" in r.stdout
    assert (tmp_path / "sine100_fb" / "metadata.yaml").exists()
    again = bench("run", "--profile", "sine100", "--duration", "0.3", "--out", str(tmp_path))
    assert again.returncode == 2 and "exists already" in again.stderr


def test_bad_input_is_refused_before_anything_runs(tmp_path):
    r = bench("run", "--profile", "sine100", "--set", "drive_plant.adc.bits=40", "--out", str(tmp_path))
    assert r.returncode == 2
    assert "adc.bits = 40" in r.stderr and "allowed" in r.stderr and "Traceback" not in r.stderr
    assert not list(tmp_path.iterdir())
    r = bench("run", "--profile", "sine100", "--controllers", "dobb", "--out", str(tmp_path))
    assert r.returncode == 2 and "dobq400" in r.stderr and "Traceback" not in r.stderr
    # a frozen FxLMS run without trained weights says how to get them
    r = bench("run", "--profile", "sine100", "--controllers", "fxlms", "--out", str(tmp_path))
    assert r.returncode == 2 and "weights_from" in r.stderr and "fxlmsad" in r.stderr
    assert not list(tmp_path.iterdir())


def test_analyze_refuses_garbage_plainly(tmp_path):
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "metadata.yaml").write_text("not: a bag\n")
    r = bench("analyze", str(tmp_path / "junk"))
    assert r.returncode == 2 and "Traceback" not in r.stderr and "junk" in r.stderr


def test_small_campaign_writes_summary_and_report(tmp_path):
    camp = tmp_path / "c.yaml"
    camp.write_text("campaign: tiny\nruns:\n  - profiles: [sine200]\n    controllers: [fb]\n"
                    "    bench: {duration_s: 0.3}\n"
                    "  - profiles: [sine200]\n    controllers: [fb]\n    drive: literal\n    tag: literal\n"
                    "    bench: {duration_s: 0.3}\n")
    out = tmp_path / "out"
    r = bench("campaign", str(camp), "--out", str(out), "--quiet")
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert set(s) >= {"campaign", "config_hash", "version", "open_loop", "runs"}
    assert set(s["runs"]) == {"sine200_fb", "sine200_fb@literal"}
    run = s["runs"]["sine200_fb"]
    for key in ("profile", "controllers", "bag", "status", "samples", "pes_amp_um", "pes_rms_um", "pes_peak_um",
                "base_accel_rms_g", "base_accel_amp_g", "reduction_pct"):
        assert key in run
    assert run["status"] == "ok" and run["samples"] == 6000 and run["reduction_pct"] is None
    assert run["base_accel_amp_g"] == pytest.approx(1.0, rel=0.01)
    report = (out / "report.md").read_text()
    assert "sine200_fb@literal" in report and (out / "report.html").exists()
    assert (out / "figures" / "open_loop_bode.png").exists()


def test_campaign_file_errors_name_the_key(tmp_path):
    camp = tmp_path / "c.yaml"
    camp.write_text("campaign: bad\nruns:\n  - profiles: [sine40]\n    controller: [fb]\n")
    r = bench("campaign", str(camp), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "controller" in r.stderr and "allowed" in r.stderr
    assert not (tmp_path / "o").exists()


def test_resume_keeps_finished_runs_and_redoes_broken_ones(tmp_path):
    camp = tmp_path / "c.yaml"
    camp.write_text("campaign: tiny\nruns:\n  - profiles: [sine100, sine200]\n    controllers: [fb]\n"
                    "    bench: {duration_s: 0.25, settle_s: 0.05}\n")
    out = tmp_path / "out"
    assert bench("campaign", str(camp), "--out", str(out), "--quiet").returncode == 0
    kept = (out / "sine100_fb" / "metadata.yaml").stat().st_mtime_ns
    (next((out / "sine200_fb").glob("*.mcap"))).write_bytes(b"\x89MCAP0\r\n")   # a bag cut short
    r = bench("campaign", str(camp), "--out", str(out), "--resume")
    assert r.returncode == 0, r.stderr
    assert "1 finished run(s) kept, 1 to run" in r.stderr
    assert (out / "sine100_fb" / "metadata.yaml").stat().st_mtime_ns == kept
    assert (out / "sine200_fb.failed-1").exists()
    s = json.loads((out / "summary.json").read_text())
    assert set(s["runs"]) == {"sine100_fb", "sine200_fb"} and s["runs"]["sine200_fb"]["status"] == "ok"


def test_analyze_a_folder_gives_reductions_psd_and_weight_convergence(tmp_path):
    from hdd_bench.bags.reader import read_run_bag
    from hdd_bench.run.build import build_run
    from hdd_bench.run.direct import run_direct
    for cset in ("fb", "dob", "fxlmsad"):
        run_direct(build_run("sine100", cset, bench={"duration_s": 0.4, "settle_s": 0.1}), tmp_path / f"sine100_{cset}")
    r = bench("analyze", str(tmp_path), "--json", "--psd")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    fb, dob, ad = out["sine100_fb"], out["sine100_dob"], out["sine100_fxlmsad"]
    assert dob["reduction_pct"] == pytest.approx(100 * (1 - dob["pes_amp_um"] / fb["pes_amp_um"]))
    assert fb["reduction_pct"] is None            # as in summary.json: null for the fb run itself
    assert fb["psd"]["pes_peak_hz"] == pytest.approx(100.0, abs=5.0)
    w = read_run_bag(tmp_path / "sine100_fxlmsad").weights
    conv = ad["fxlms_weights"]
    assert conv["snapshots"] == w.shape[0] and conv["final_norm"] == pytest.approx(float(np.linalg.norm(w[-1])))
    assert 0.0 <= conv["settling_time_s"] < 0.4
