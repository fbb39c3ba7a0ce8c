"""Physics sanity of the PAM joint plant core (pam_sim.plant), no ROS."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from pam_sim.disturbances import DisturbanceSchedule, LoadEvent, ParameterChange
from pam_sim.parameters import ConfigError
from pam_sim.plant import PamJointParams, PamJointPlant

BAR = 1e5


def run(plant: PamJointPlant, voltages) -> np.ndarray:
    """Step ``plant`` through ``voltages``; rows (t, θ_true, θ_meas, ω, P1, P2, load, effort)."""
    rows = []
    for u in voltages:
        m = plant.step(u)
        rows.append((m.time, m.true_position, m.position, m.true_velocity,
                     m.pressure_agonist, m.pressure_antagonist, m.load_torque, m.effort))
    return np.array(rows)


def test_centre_equilibrium_is_at_rest_near_2_5_bar_gauge():
    plant = PamJointPlant(PamJointParams(noise_std=0.0))
    first = plant.reset()
    gauge = plant.centre_pressure - plant.params.atmospheric_pressure
    assert 2.2 * BAR < gauge < 2.8 * BAR
    assert first.pressure_agonist == first.pressure_antagonist == plant.centre_pressure
    out = run(plant, [5.0] * 300)
    assert np.max(np.abs(out[:, 1])) < 1e-12
    assert np.max(np.abs(out[:, 3])) < 1e-12
    assert np.max(np.abs(out[:, 4:6] - plant.centre_pressure)) < 1e-6 * BAR
    assert np.all(out[:, 2] == 0.0)       # no noise: the encoder reads 0


@pytest.mark.parametrize('v', [0.03, 0.2, 1.0, 5.0])
def test_mirror_symmetry(v):
    params = PamJointParams(noise_std=0.0)
    up = run(PamJointPlant(params), [5.0 + v] * 150)
    down = run(PamJointPlant(params), [5.0 - v] * 150)
    np.testing.assert_allclose(up[:, 1], -down[:, 1], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(up[:, 4], down[:, 5], rtol=1e-9)
    assert np.max(np.abs(up[:, 1])) > math.radians(1.0)


def test_agonist_inflates_and_turns_joint_positive_above_5_volt():
    plant = PamJointPlant(PamJointParams(noise_std=0.0))
    out = run(plant, [5.3] * 30)
    assert out[-1, 1] > math.radians(5.0)
    assert out[-1, 4] > plant.centre_pressure > out[-1, 5]
    assert out[0, 7] > 0.0     # net muscle torque positive while it accelerates the joint


@pytest.mark.parametrize('changes, message', [
    ({'inertia': -0.03}, 'inertia must be > 0'),
    ({'inertia': 0.0}, 'inertia must be > 0'),
    ({'sample_time': 0.0}, 'sample_time must be >= 0.0001'),
    ({'sample_time': -0.01}, 'sample_time must be >= 0.0001'),
    ({'integration_steps': 0}, 'integration_steps must be >= 1'),
    ({'supply_pressure': 1.0e5}, 'supply_pressure must be >= 150000'),
    ({'supply_pressure': 1.6e5, 'atmospheric_pressure': 1.19e5}, None),
    ({'noise_std': float('nan')}, 'noise_std must be finite'),
    ({'linear_pressure_ratio': 0.9, 'critical_pressure_ratio': 0.9},
     'linear_pressure_ratio must be > critical_pressure_ratio'),
    ({'pre_contraction': 0.19, 'braid_angle': math.radians(40.0)},
     'pre_contraction must be < 0.1599'),
])
def test_invalid_params_refused_with_reason(changes, message):
    if message is None:
        PamJointParams(**changes)        # a valid corner: must not raise
        return
    with pytest.raises(ConfigError, match=message):
        PamJointParams(**changes)
