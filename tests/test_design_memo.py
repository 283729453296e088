"""Designs kept by their inputs (hdd_common.memo): a kept design is the one made anew, bit for bit,
its key holds every value it is made of, and nobody can edit it in place."""
import copy

import numpy as np
import pytest

from hdd_bench.analysis.linear_loop import CONTROLLER_MODELS, controller_state_space
from hdd_bench.core import Catalogue
from hdd_common.memo import DesignMemo, params_key, read_only
from hdd_controllers.dob import NOMINAL_ELECTRONICS, nominal_continuous
from hdd_plant.drive import FORCE_CHAINS, force_chain
from hdd_plant.linear import SENSOR_MODELS, accel_pair_model


def _arrays(ss):
    return [ss.A, ss.B, ss.C, ss.D]


def _changed(value):
    """``value`` changed in a way its type allows (None: a value to leave alone)."""
    if isinstance(value, bool):
        return not value
    if isinstance(value, (int, float)):
        return value * 1.1 + 1
    if isinstance(value, list) and value and all(isinstance(x, (int, float)) for x in value):
        return [x * 1.1 + 1 for x in value]
    return None


@pytest.mark.parametrize("memo, design", [(FORCE_CHAINS, force_chain), (NOMINAL_ELECTRONICS, nominal_continuous)],
                         ids=["force chain", "observer's nominal plant"])
def test_a_kept_drive_designs_key_holds_every_drive_value_it_is_made_of(defaults, literal, memo, design):
    # a value the key leaves out would give a later drive an earlier drive's design: for every
    # drive_plant value in turn, the answer with the memo kept must be a fresh design's
    for base in (defaults["drive_plant"], literal["drive_plant"]):
        for key, value in base.items():
            new = _changed(value)
            if new is None:
                continue
            p = {**copy.deepcopy(base), key: new}
            memo.clear()
            design(base)                    # kept, under the base values' key
            try:
                given = design(p)
            except (ValueError, ZeroDivisionError, np.linalg.LinAlgError):
                continue                    # a value the design refuses: nothing is kept for it
            memo.clear()
            fresh = design(p)
            for a, b in zip(_arrays(given), _arrays(fresh)):
                assert a.shape == b.shape and np.array_equal(a, b), key
    memo.clear()


def test_drives_that_share_their_electronics_share_one_force_chain(defaults):
    FORCE_CHAINS.clear()
    p = defaults["drive_plant"]
    first = force_chain(p)
    other = {**p, "actuator.k_h": p["actuator.k_h"] * 1.07, "actuator.l_gy": p["actuator.l_gy"] * 0.9}
    assert force_chain(other) is first
    assert (FORCE_CHAINS.hits, FORCE_CHAINS.misses) == (1, 1)
    changed = force_chain({**p, "notch.zeta": p["notch.zeta"] * 1.5})
    assert changed is not first and FORCE_CHAINS.misses == 2
    FORCE_CHAINS.clear()


def test_a_kept_design_cannot_be_edited_in_place(defaults):
    SENSOR_MODELS.clear()
    model = accel_pair_model(defaults["accel_pair"])
    with pytest.raises(ValueError, match="read-only"):
        model.A[0, 0] = 1.0
    # and the one asked for again is the same, made once
    assert accel_pair_model(copy.deepcopy(defaults["accel_pair"])) is model
    SENSOR_MODELS.clear()


def test_a_controllers_kept_model_is_the_model_made_anew_and_keys_on_its_parameters(defaults):
    spec = Catalogue.load().specs["servo"]
    ts = defaults["servo"]["sample_time_s"]
    CONTROLLER_MODELS.clear()
    kept = controller_state_space(spec, defaults["servo"], ts)
    assert controller_state_space(spec, copy.deepcopy(defaults["servo"]), ts) is kept
    CONTROLLER_MODELS.clear()
    fresh = controller_state_space(spec, defaults["servo"], ts)
    assert all(np.array_equal(a, b) for a, b in zip(_arrays(kept), _arrays(fresh)))
    louder = controller_state_space(spec, {**defaults["servo"], "gain_scale": 1.5 * defaults["servo"]["gain_scale"]}, ts)
    assert louder is not kept and not all(np.array_equal(a, b) for a, b in zip(_arrays(louder), _arrays(fresh)))
    CONTROLLER_MODELS.clear()


def test_the_memo_keeps_its_last_designs_and_counts_its_requests():
    memo = DesignMemo("test", size=2)
    made = []

    def make(x):
        made.append(x)
        return np.array([float(x)])
    for x in (1, 2, 1, 3, 2):
        memo.get(x, lambda x=x: make(x))
    # 1 and 2 made, 1 given, 3 made (2 dropped: the oldest), 2 made again
    assert made == [1, 2, 3, 2] and (memo.hits, memo.misses) == (1, 4)
    assert not memo.get(3, lambda: make(9)).flags.writeable


def test_params_keys_tell_types_and_lists_apart():
    assert params_key({"a": 1}) != params_key({"a": 1.0})
    assert params_key({"a": True}) != params_key({"a": 1})
    assert params_key({"a": [1.0, 2.0]}) == params_key({"a": [1.0, 2.0]})
    assert params_key({"a": np.zeros(2).tolist(), "b": 1}) == params_key({"b": 1, "a": [0.0, 0.0]})
    assert params_key({"a": [[1.0]]}) != params_key({"a": [[2.0]]})     # unhashable: its JSON text
    assert read_only((np.zeros(1), 3))[1] == 3
