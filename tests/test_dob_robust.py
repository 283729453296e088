"""The robust observer design over a population (hdd_bench.studies.robust_observer): its stability verdict is the
bench's own refusal, its predicted reduction is what a run measures, and what it proposes runs on
every drive.  Eight drives drawn from config/campaigns/population.yaml's distributions."""
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from hdd_bench.analysis.loop import ObserverOpenLoop
from hdd_bench.analysis.metrics import analyze_run
from hdd_bench.bags.reader import read_run_bag
from hdd_bench.plans.population_spec import read_population
from hdd_bench.run.build import build_run, loop_verdict
from hdd_bench.run.direct import run_direct
from hdd_bench.run.stability import linear_loop_decays
from hdd_bench.studies import robust_observer as dr
from hdd_common.params import ConfigError

ROOT = Path(__file__).resolve().parents[1]
Q_HZ = (5000.0, 2500.0, 1500.0, 700.0)
# relaxed so that the eight drives have a proposal (at the defaults, 0.2 and 10 deg, none does:
# the feedback loop alone is at 0.23)
MIN_SM, MIN_PM = 0.1, 5.0


@pytest.fixture(scope="module")
def pop8(tmp_path_factory):
    """The first eight drives of the real population (drive i depends on the seed and i only)."""
    data = yaml.safe_load((ROOT / "config/campaigns/population.yaml").read_text())
    data["population"].update({"drives": 8, "controllers": ["fb", "dob"]})
    data["population"].pop("sweep")
    path = tmp_path_factory.mktemp("pop") / "pop8.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.fixture(scope="module")
def design(pop8):
    return dr.robust_design(pop8, Q_HZ, MIN_SM, MIN_PM)


@pytest.fixture(scope="module")
def pf(pop8):
    return read_population(pop8)


@pytest.fixture(scope="module")
def designs(pf):
    return dr.observer_designs(pf, Q_HZ)


def _run(pf, designs, q, tag, profile="sine100", extra=(), allow_unstable=False, **bench):
    varied = dr.drawn_drives(pf)[tag] if tag != "nominal" else {}
    return build_run(profile, "dob", drive=pf.drive, layers=pf.layers(designs[q], tag, varied) + list(extra),
                     bench={**pf.bench, **bench, **({"allow_unstable": True} if allow_unstable else {})},
                     run_id=f"{profile}_dob@{tag}")


def test_the_eigenvalues_give_the_benchs_own_refusal(pf, designs):
    """At Q 5 kHz some of the eight drives are stable and some not; the closed loop's eigenvalues
    (python-control's feedback of the observer's closed form), the poles of the loop the bench
    builds from the declared linear models (what it refuses a run by) and linear_loop_decays (the
    impulse check of a loop without a model) agree on every one."""
    verdicts = {}
    for tag in dr.drawn_drives(pf):
        run = _run(pf, designs, 5000.0, tag, allow_unstable=True)
        radius = dr.spectral_radius(run.params)
        decays, ratio = linear_loop_decays(run, ("servo", "disturbance_observer"))
        assert (radius < 1.0) == decays, (tag, radius, ratio)
        assert abs(loop_verdict(run).radius - radius) < 1e-9
        verdicts[tag] = decays
    assert any(verdicts.values()) and not all(verdicts.values()), verdicts


def test_a_drive_stable_but_ringing_is_run_by_the_bench_from_its_poles(tmp_path):
    """Drives 65 and 77 of the real population (a drive depends on the seed and its index only) have,
    at Q 5 kHz, an arm-mode pole at |z| ~ 0.9999: slow to ring down (the impulse is not down by
    1e-3 after 0.2 s, which once made the bench refuse them), but stable.  The bench now checks the
    observer's loop from its declared linear model's poles, so it runs them; the assessment says so."""
    data = yaml.safe_load((ROOT / "config/campaigns/population.yaml").read_text())
    data["population"].update({"controllers": ["fb", "dob"]})
    data["population"].pop("sweep")
    path = tmp_path / "pop100.yaml"
    path.write_text(yaml.safe_dump(data))
    pf = read_population(path)
    designs = dr.observer_designs(pf, [5000.0])
    drives = dr.drawn_drives(pf)
    for tag in ("d065", "d077"):
        run = dr.drive_run(pf, designs[5000.0], tag, drives[tag])
        _, (a,) = dr.assess_drive(tag, run, [5000.0])
        assert 0.9998 < a.spectral_radius < 1.0 and a.stable
        assert a.accepted and a.works
        built = build_run("random", "dob", drive=pf.drive, layers=pf.layers(designs[5000.0], tag, drives[tag]),
                          bench=pf.bench)
        verdict = loop_verdict(built)
        assert verdict.stable and abs(verdict.radius - a.spectral_radius) < 1e-9


def test_the_margins_are_the_observer_loops_and_the_dip_is_found_exactly(pf, designs):
    """assess_drive's margins against ObserverOpenLoop.margins() on its default 20000-point grid:
    the phase margin to 0.01 deg; min |1 + L| at least as deep as python-control's interpolated one
    and equal to the minimum of the exact response on a grid ten times finer than the bench's."""
    tag = "d003"                              # its smallest margin sits at the ~4.4 kHz arm mode at 2.5 kHz
    run = _run(pf, designs, 2500.0, tag, allow_unstable=True)
    params = run.params
    _, (a,) = dr.assess_drive(tag, run, [2500.0])
    ol = ObserverOpenLoop(params["drive_plant"], params["servo"], params["disturbance_observer"])
    bench = ol.margins()
    assert a.phase_margin_deg == pytest.approx(bench.phase_margin_deg, abs=0.01)
    assert a.stability_margin <= bench.stability_margin + 1e-9
    f = np.linspace(0.98, 1.02, 4001) * a.stability_margin_hz
    dense = float(np.min(np.abs(1 + ol.response(f))))
    assert a.stability_margin == pytest.approx(dense, abs=2e-4)
    assert a.stability_margin <= dense + 1e-9


def test_the_closed_form_reduction_is_what_a_sine_run_measures(pf, designs, tmp_path):
    """A drawn drive that is stable at Q 2.5 kHz, sine100 through the whole bench, fb and dob with
    ideal converters: 1 - PES_dob / PES_fb within 3 % (relative, of the ratio) of the prediction,
    as tests/test_dob.py checks it on the nominal drive."""
    tag = next(t for t in dr.drawn_drives(pf)
               if dr.spectral_radius(_run(pf, designs, 2500.0, t, allow_unstable=True).params) < 1)
    ideal = [("test", {"drive_plant": {"adc.quantize": False, "dac.quantize": False},
                       "accel_pair": {"noise_density": 0.0}})]
    _, (a,) = dr.assess_drive(tag, _run(pf, designs, 2500.0, tag), [2500.0])
    assert a.works
    amps = {}
    for cset in ("fb", "dob"):
        varied = dr.drawn_drives(pf)[tag]
        cfg = build_run("sine100", cset, drive=pf.drive, layers=pf.layers(designs[2500.0], tag, varied) + ideal,
                        bench={**pf.bench, "duration_s": 0.5, "settle_s": 0.2}, run_id=f"sine100_{cset}@{tag}")
        run_direct(cfg, tmp_path / cset)
        amps[cset] = analyze_run(read_run_bag(tmp_path / cset))["pes_amp_um"]
    assert amps["dob"] / amps["fb"] == pytest.approx(1 - a.reduction[100.0], rel=0.03)
    assert a.reduction[100.0] > 0.5


def test_the_proposed_observer_runs_on_every_drive(design, pf, designs, tmp_path):
    """The proposal keeps all eight drives stable: each one's short direct run with it is built (not
    refused) and ends ok.  The nominal 5 kHz design is refused on some of them -- the check bites."""
    assert design.candidate(5000.0).fraction_working < 1
    assert design.proposed is not None and design.proposed.q_cutoff_hz < 5000.0
    q = design.proposed.q_cutoff_hz
    assert design.proposed.fraction_working == 1.0 and design.proposed.quiet_ok()
    assert design.proposed.worst("stability_margin")[0] >= MIN_SM
    refused = 0
    for tag in dr.drawn_drives(pf):
        cfg = _run(pf, designs, q, tag, duration_s=0.3, settle_s=0.1)
        res = run_direct(cfg, tmp_path / tag)
        assert res.status == "ok", (tag, res.status)
        assert read_run_bag(tmp_path / tag).status["status"] == "ok"
        try:
            _run(pf, designs, 5000.0, tag)
        except ConfigError as exc:
            assert "unstable" in str(exc)
            refused += 1
    assert refused == sum(not d.works for d in design.candidate(5000.0).drives) > 0


def test_the_quiet_run_sees_the_inverse_amplify_the_noise(design):
    """With PES noise alone the 5 kHz observer saturates the DAC, a low Q does not; the peak
    command falls with Q.  And no proposal saturates."""
    quiet = {c.q_cutoff_hz: c.quiet for c in design.candidates}
    assert quiet[5000.0]["dac_saturations"] > 0
    assert quiet[700.0]["dac_saturations"] == 0
    peaks = [quiet[q]["u_cmd_peak_v"] for q in sorted(quiet)]
    assert peaks == sorted(peaks)


def test_the_random_ratio_is_one_without_an_observer_and_weights_low_frequencies():
    f = np.geomspace(1.0, 9990.0, 2000)
    loop = 1e3 / (1j * f) ** 2
    shaker = {"profile.hold_s": 1e-3, "washout_hz": 1.0}
    assert dr.random_rms_ratio(f, loop, loop, shaker) == pytest.approx(1.0)
    w = dr.random_pes_weight(f, shaker)
    assert w[np.searchsorted(f, 1000.0)] == pytest.approx(0.0, abs=1e-12 * w.max())     # the hold's first null


def test_bad_candidates_are_refused_by_name():
    with pytest.raises(ConfigError, match="between 0 and Nyquist"):
        dr.check_candidates([5000, 12000], 50e-6)
    with pytest.raises(ConfigError, match="give numbers in Hz"):
        dr.check_candidates(["fast"], 50e-6)
    assert dr.check_candidates([400, 5000, 400], 50e-6) == [5000.0, 400.0]


def test_cli_population_json_and_plot(pop8, tmp_path, capsys):
    from hdd_bench.cli.commands import main
    png = tmp_path / "tradeoff.png"
    assert main(["dob-design", "--population", str(pop8), "--q-hz", "5000,1500", "--min-stability-margin", "0.1",
                 "--min-phase-margin-deg", "5", "--json", "--plot", str(png)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["proposed_q_cutoff_hz"] == 1500.0
    assert [c["q_cutoff_hz"] for c in out["candidates"]] == [5000.0, 1500.0]
    assert out["candidates"][0]["unstable_drives"] and not out["candidates"][1]["unstable_drives"]
    assert png.stat().st_size > 10_000
    assert main(["dob-design", "--population", str(pop8), "--drive", "literal"]) == 2
    assert "drop --drive" in capsys.readouterr().err
