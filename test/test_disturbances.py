"""Load-torque and parameter-change schedules (pam_sim.disturbances)."""

from __future__ import annotations

import math

import pytest

from pam_sim.disturbances import DisturbanceSchedule, LoadEvent, ParameterChange
from pam_sim.parameters import ConfigError


def test_step_ramp_duration_and_permanent_load_add_up():
    schedule = DisturbanceSchedule(
        loads=(LoadEvent(time=1.0, torque=2.0),
               LoadEvent(time=2.0, torque=-1.0, ramp_time=0.5, duration=1.0)),
        permanent_load=0.25)
    expected = {0.0: 0.25, 0.999: 0.25, 1.0: 2.25, 2.0: 2.25, 2.25: 1.75, 2.5: 1.25,
                2.999: 1.25, 3.0: 2.25, 100.0: 2.25}
    for t, torque in expected.items():
        assert schedule.load_torque(t) == pytest.approx(torque), t
    assert schedule.has_loads
    assert not DisturbanceSchedule(permanent_load=1.0).has_loads


def test_changes_sorted_by_time():
    schedule = DisturbanceSchedule(changes=(ParameterChange(10.0, 'inertia', 0.06),
                                            ParameterChange(2.0, 'viscous_damping', 0.3)))
    assert [c.time for c in schedule.changes] == [2.0, 10.0]


def test_from_arrays_matches_explicit_schedule():
    built = DisturbanceSchedule.from_arrays(
        load_times=[1.0, 3.0], load_torques=[1.2, -0.5], load_durations=[math.inf, 2.0],
        load_ramps=[0.0, 0.5], permanent_load=0.1, change_times=[10.0],
        change_names=['inertia'], change_values=[0.06])
    explicit = DisturbanceSchedule(
        loads=(LoadEvent(1.0, 1.2), LoadEvent(3.0, -0.5, 2.0, 0.5)), permanent_load=0.1,
        changes=(ParameterChange(10.0, 'inertia', 0.06),))
    assert built == explicit
    defaults = DisturbanceSchedule.from_arrays(load_times=[1.0], load_torques=[1.0])
    assert defaults.loads == (LoadEvent(1.0, 1.0, math.inf, 0.0),)
    assert DisturbanceSchedule.from_arrays() == DisturbanceSchedule()


@pytest.mark.parametrize('kwargs, message', [
    ({'load_times': [1.0], 'load_torques': []}, 'load_torques has 0 values'),
    ({'load_times': [1.0], 'load_torques': [1.0], 'load_ramps': [0.1, 0.2]},
     'load_ramps has 2 values'),
    ({'change_times': [1.0], 'change_names': [], 'change_values': [1.0]},
     'must have the same length'),
    ({'load_times': [-1.0], 'load_torques': [1.0]}, 'load time must be finite and >= 0'),
    ({'load_times': [1.0], 'load_torques': [math.nan]}, 'load torque must be finite'),
    ({'load_times': [1.0], 'load_torques': [1.0], 'load_durations': [0.0]},
     'load duration must be > 0'),
    ({'load_times': [1.0], 'load_torques': [1.0], 'load_ramps': [-0.1]},
     'ramp_time must be finite and >= 0'),
    ({'change_times': [math.inf], 'change_names': ['inertia'], 'change_values': [1.0]},
     'parameter change time must be finite'),
    ({'change_times': [1.0], 'change_names': [''], 'change_values': [1.0]},
     'needs a parameter name'),
    ({'permanent_load': math.inf}, 'permanent_load must be finite'),
])
def test_malformed_schedules_refused(kwargs, message):
    with pytest.raises(ConfigError, match=message):
        DisturbanceSchedule.from_arrays(**kwargs)
