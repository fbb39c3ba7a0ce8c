"""The ROS-free core loop of ``pam_control.core_loop``: law options, fallback count, events."""

from __future__ import annotations

import math

import numpy as np

from pam_control.core_loop import LADDER_STEPS, hold, ladder, run_core_loop
from pam_control.mvc import MvcConfig, cancellation_problem
from pam_identify.arx import ArxModel
from pam_sim.disturbances import ParameterChange

# An integrator model like the demo's least-squares fit: B has a zero at |z| ≈ 1.09.
OUTSIDE_ZERO = ArxModel(a=(-0.955, -0.464, 0.483), b=(0.00192, 0.0014, 0.00227), delay=1,
                        integrator=True)


def test_refusing_mvc_counts_its_fallback_and_the_literal_law_rails() -> None:
    assert cancellation_problem(OUTSIDE_ZERO, MvcConfig()) is not None
    refusing = run_core_loop('mvc', OUTSIDE_ZERO, hold, 1.5, adaptive=False)
    literal = run_core_loop('mvc', OUTSIDE_ZERO, hold, 1.5, adaptive=False,
                            law_fields={'mvc_strict': True})
    assert refusing.estimator is None and refusing.fallback_fraction == 1.0
    assert refusing.metrics.saturation_fraction == 0.0
    # the literal law cancels the outside zero: no fallback, the valve on a rail most of the time
    assert literal.fallback_fraction == 0.0
    assert literal.metrics.saturation_fraction > 0.5
    assert np.all((literal.voltage >= 0.0) & (literal.voltage <= 10.0))


def test_ladder_steps_and_parameter_changes_are_judged() -> None:
    change = ParameterChange(5.5, 'inertia', 0.06)
    run = run_core_loop('pid', None, ladder, 6.0, adaptive=False, changes=(change,))
    assert [s.time for s in run.metrics.steps] == [LADDER_STEPS[0]]
    assert math.isclose(run.metrics.steps[0].target, math.radians(10.0))
    [event] = run.metrics.disturbances
    assert event.time == 5.5 and 'inertia' in event.label
    assert run.angle.shape == run.voltage.shape == (600,)
