"""Each sub-system's parameters are built by name from its own config section (the config field
is the only declaration; phantomjam.engine.params.by_name)."""

from __future__ import annotations

import numpy as np
import pytest

from phantomjam.config import Scenario, with_updates
from phantomjam.driver.foot import FootParams
from phantomjam.engine import params_of
from phantomjam.engine.params import by_name

# a value off every default, per config key, and where params_of puts it
CHANGED = {
    "ego.human.foot_stiffness_npr": (123.0, lambda p: p.foot.foot_stiffness_npr),
    "ego.human.foot_damping_nspr": (7.5, lambda p: p.foot.foot_damping_nspr),
    "ego.human.neural_lag_s": (0.031, lambda p: p.foot.neural_lag_s),
    "ego.human.compliance": (0.4, lambda p: p.compliance.compliance),
    "ego.human.compliance_time_s": (0.9, lambda p: p.compliance.compliance_time_s),
    "ego.human.compliance_memory_s": (4.5, lambda p: p.compliance.compliance_memory_s),
    "ego.failure.fed_gap_m": (500.0, lambda p: p.session.fed_gap_m),
    "ego.failure.end_after_control_s": (12.0, lambda p: p.session.end_after_control_s),
    "metrics.standstill_mps": (0.2, lambda p: p.session.standstill_mps),
    "ego.controller.automation_stiffness_npr": (
        4000.0,
        lambda p: p.rig.controller.automation_stiffness_npr,
    ),
    "ego.accelerator.stiffness_npr": (150.0, lambda p: p.rig.controller.accel_pedal.stiffness_npr),
    "traffic.min_gap_m": (2.5, lambda p: p.traffic.car_following.min_gap_m),
    "traffic.comfort_decel_mps2": (1.7, lambda p: p.traffic.car_following.comfort_decel_mps2),
    "traffic.coolness": (0.9, lambda p: p.traffic.car_following.coolness),
    "traffic.max_decel_mps2": (8.0, lambda p: p.traffic.max_decel_mps2),
}


@pytest.mark.parametrize("key", sorted(CHANGED))
def test_each_parameter_comes_from_its_config_field(key):
    value, where = CHANGED[key]
    default = np.asarray(where(params_of(Scenario())))
    got = np.asarray(where(params_of(with_updates(Scenario(), **{key: value}))))
    assert not np.any(default == np.float32(value))  # the test changes something
    assert got.dtype == np.float32
    np.testing.assert_array_equal(got, np.float32(value))


def test_per_vehicle_fields_have_one_value_per_car():
    sc = with_updates(Scenario(), **{"ring.vehicles": 7, "traffic.min_gap_m": 2.5})
    tr = params_of(sc).traffic
    assert tr.car_following.min_gap_m.shape == (7,)
    assert tr.max_decel_mps2.shape == (7,)
    # the human driver's car following is the traffic's, one value (the ego's own intent)
    assert params_of(sc).human.car_following.min_gap_m.shape == ()


def test_by_name_names_the_missing_field():
    with pytest.raises(TypeError, match=r"FootParams\.foot_stiffness_npr: no field"):
        by_name(FootParams, Scenario().ego.failure)
