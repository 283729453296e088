"""Declared parameters: validation with the schema's words, generated files in step."""
from pathlib import Path

import pytest

from hdd_bench.core.bench_schema import all_schemas
from hdd_bench.reports.docs_gen import project_specs
from hdd_bench.run.build import build_run, load_param_file
from hdd_common.params import ConfigError, render_yaml

# this repository's own schemas (a user's other installed plugins are theirs)
ALL_SCHEMAS = all_schemas(project_specs())

ROOT = Path(__file__).resolve().parents[1]


def write(tmp_path, text, name="p.yaml"):
    f = tmp_path / name
    f.write_text(text)
    return f


def test_generated_parameter_files_are_up_to_date():
    for name, schema in ALL_SCHEMAS.items():
        text = (ROOT / "config" / "params" / f"{name}.yaml").read_text()
        assert text.split("\n", 1)[1] == render_yaml(schema), f"run: hdd-bench params --write config/params ({name})"


def test_generated_files_load_back_to_the_defaults():
    for name, schema in ALL_SCHEMAS.items():
        loaded = load_param_file(ROOT / "config" / "params" / f"{name}.yaml")
        assert schema.validate(loaded[name], name) == schema.defaults()


def test_every_model_ambiguity_is_a_named_key():
    # every model ambiguity is a named key
    keys = {f"{n}.{p}" for n, s in ALL_SCHEMAS.items() for p in s.defaults()}
    for key in ["servo.gain_scale", "drive_plant.actuator.arm_mode_scale", "drive_plant.actuator.reading",
                "drive_plant.loop.delay_s", "drive_plant.loop.delay_includes_hold", "drive_plant.vcm_lpf.order",
                "drive_plant.vcm_lpf.zeta", "accel_pair.lpf.order", "drive_plant.base.b_sm",
                "shaker.g_radius_m", "shaker.profile.hold_s", "disturbance_observer.rho",
                "fxlms_ff.sample_time_s", "fxlms_ff.mu"]:
        assert key in keys


def test_unknown_key_is_named_with_a_suggestion(tmp_path):
    f = write(tmp_path, "drive_plant:\n  ros__parameters:\n    actuator:\n      l_hh: 0.07\n")
    with pytest.raises(ConfigError) as e:
        build_run("sine40", "fb", layers=[(str(f), load_param_file(f))])
    msg = str(e.value)
    assert str(f) in msg and "actuator.l_hh" in msg and "actuator.l_h" in msg


def test_wrong_type_and_range_name_the_key_and_the_allowed_range(tmp_path):
    f = write(tmp_path, "servo:\n  ros__parameters:\n    k_1: four\n")
    with pytest.raises(ConfigError, match=r"k_1 = 'four': wrong type; allowed: a number > 0"):
        build_run("sine40", "fb", layers=[(str(f), load_param_file(f))])
    f = write(tmp_path, "drive_plant:\n  ros__parameters:\n    adc:\n      bits: 40\n")
    with pytest.raises(ConfigError, match=r"adc.bits = 40: above the allowed range; allowed: an integer >= 4 and <= 24"):
        build_run("sine40", "fb", layers=[(str(f), load_param_file(f))])
    f = write(tmp_path, "servo:\n  ros__parameters:\n    loopgain: 3.1\n")
    with pytest.raises(ConfigError, match="loopgain"):
        build_run("sine40", "fb", layers=[(str(f), load_param_file(f))])


def test_yaml_syntax_error_names_file_and_line(tmp_path):
    f = write(tmp_path, "servo:\n  ros__parameters:\n    k_1: [4.0\n")
    with pytest.raises(ConfigError, match=r"p.yaml: line \d+, column \d+: YAML syntax error"):
        load_param_file(f)


def test_unknown_node_and_missing_ros_parameters(tmp_path):
    with pytest.raises(ConfigError, match="unknown node 'plant'"):
        load_param_file(write(tmp_path, "plant:\n  ros__parameters: {}\n"))
    with pytest.raises(ConfigError, match="ros__parameters"):
        load_param_file(write(tmp_path, "servo:\n  k_1: 4.0\n"))


def test_values_only_the_cores_can_judge_are_refused_before_a_run():
    with pytest.raises(ConfigError, match="hold_s"):
        build_run("random", "fb", layers=[("cli", {"shaker": {"profile.hold_s": 1.23e-4}})])
    with pytest.raises(ConfigError, match="delay_s"):
        build_run("sine40", "fb", layers=[("cli", {"drive_plant": {"loop.delay_s": 10e-6}})])


def test_every_shipped_controller_set_builds_with_what_it_sets():
    import yaml
    shipped = yaml.safe_load((ROOT / "config" / "controller_sets.yaml").read_text())
    # the paper's sets (the experiments' table), read from the shipped file, not from the code, and
    # the observer variants that show where its DAC saturations come from
    assert set(shipped) == {"fb", "iir", "fxlmsad", "fxlms", "dob", "dobq400", "fxlmsdob", "dobideal", "dobnoise",
                            "dobrobust"}
    for cset, body in shipped.items():
        layers = [("t", {"fxlms_ff": {"weights": [0.0] * 40}})] if body.get("weights_from_run") else []
        cfg = build_run("sine40", cset, layers=layers, bench={"duration_s": 0.3})
        assert list(cfg.controllers) == body["controllers"]
        for node, values in (body.get("params") or {}).items():
            for key, value in values.items():
                assert cfg.params[node][key] == value, (cset, node, key)
    assert build_run("sine40", "dobq400").params["drive_plant"]["pes.noise_rms_m"] == 0.05e-6
    with pytest.raises(ConfigError, match="controller set 'dobb' unknown"):
        build_run("sine40", "dobb")


def test_unknown_profile_and_drive():
    with pytest.raises(ConfigError, match="sine45.*known: sine40"):
        build_run("sine45", "fb")
    with pytest.raises(ConfigError, match="named drive configurations: joint_fit, literal, rigid_once"):
        build_run("sine40", "fb", drive="rigid_twice")


def test_run_records_every_parameter_and_seed():
    cfg = build_run("random", "fb", bench={"seed": 5})
    j = cfg.to_json()
    assert j["params"]["drive_plant"]["actuator.reading"] == "rigid_once"
    assert j["params"]["servo"]["gain_scale"] == 2.0
    assert j["params"]["bench"]["seed"] == 5
    assert len({j["params"][n]["seed"] for n in ("shaker", "drive_plant", "accel_pair")}) == 3
    assert build_run("random", "fb", bench={"seed": 5}).to_json() == j
    assert build_run("random", "fb", bench={"seed": 6}).to_json()["config_hash"] != j["config_hash"]


def test_every_campaign_file_in_the_repo_validates():
    """The shipped campaigns (paper, the mass-centre example) load without error, and the
    paper campaign holds every run id of the paper's experiments."""
    from pathlib import Path

    from hdd_bench.plans.campaign_file import load_campaign
    from hdd_bench.plans.population_spec import load_population
    files = sorted((Path(__file__).resolve().parents[1] / "config" / "campaigns").glob("*.yaml"))
    assert {f.stem for f in files} >= {"paper", "example_mass_centre", "population"}
    for f in files:
        if "population:" in f.read_text():
            with pytest.raises(ConfigError, match="hdd-bench population"):
                load_campaign(f)
            load_population(f)
        else:
            load_campaign(f)
    _, runs = load_campaign(files[[f.stem for f in files].index("paper")])
    ids = {r.run_id for r in runs}
    sines = [f"sine{f}" for f in (40, 60, 100, 200)]
    want = {f"{p}_{c}" for p in sines for c in ("fb", "iir", "fxlms", "dob", "dobq400", "fxlmsdob")}
    want |= {f"random_{c}" for c in ("fb", "fxlms", "dob", "fxlmsdob")}
    want |= {f"shock_{c}" for c in ("fb", "iir", "fxlms", "dob", "fxlmsdob")}
    want |= {f"stepped_{c}" for c in ("fb", "iir", "fxlms", "dob")} | {"inputfr_fb", "inputfr_dobq400"}
    want |= {"converge40_fxlmsad", "converge100_fxlmsad", "train_fxlmsad"}
    assert want <= ids
