"""
The closed loop as four console-script processes, judged from an observer (shared by tests).

A :class:`Loop` starts the nodes of one test on its harness (``use_sim_time``, the model file
for estimator and controller) and reads the simulated time, the missed periods and the settled
error after ladder steps from the observer's ``joint_states``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from process_harness import (ManagedProcess, Observer, ProcessHarness, Received, labelled,
                             stamp_seconds)

SAMPLE_TIME = 0.01  # s
LOOP_SCRIPTS = ('joint_sim', 'mrls_estimator', 'mvc_controller', 'trajectory_generator')
STEP_HEIGHT = math.radians(10.0)  # rad
SETTLED_BOUND = math.radians(1.0)  # rad: |y - r| this long after a step (one process: < 0.1°)
SETTLE_TIME = 1.0  # s after each step before the bound applies (one process: 2 % in 0.56 s)
COMMAND_TIMEOUT = 0.2  # s, joint_sim's watchdog
START_TIMEOUT = 90.0  # s: a process start takes 1 s alone, up to 10 s on a loaded machine

# Tracking is judged only when the simulator held its rate: a machine that misses periods adds
# dead time to the loop (a measured 5-11 % at load 7-8 on 2 cores made the adaptive loop lose
# the track); the safety checks hold either way.
MISSED_BOUND = 0.02


def judge_tracking(missed: float, errors: dict[str, float]) -> None:
    """
    Check the settled errors against their bound.

    Assert every settled error is within SETTLED_BOUND, or skip when more than MISSED_BOUND
    of the periods were missed (``missed``, a fraction).
    """
    text = ', '.join(f'{k} {math.degrees(v):.3f}' for k, v in errors.items())
    print(f'settled |e| [deg]: {text}; missed periods {100 * missed:.1f} %')
    if missed > MISSED_BOUND:
        pytest.skip(f'tracking not judged: the simulator missed {100 * missed:.1f} % of its '
                    f'periods (> {100 * MISSED_BOUND:.0f} %; needs a machine that holds 100 Hz); '
                    f'settled errors [deg] {text}')
    assert max(errors.values()) <= SETTLED_BOUND, text


def write_plant_model(path: Path) -> None:
    """
    Identify the plant and save its model file.

    Identify the plant as the demo does (20 s PRBS ±0.2 V, 50 ms bits, integrator ARX(3,3),
    least squares) and save the model file the estimator and the controller load.
    """
    from pam_identify.identification import identify
    from pam_identify.model_file import save_model
    from pam_sim.plant import PamJointParams, PamJointPlant

    plant = PamJointPlant(PamJointParams(), seed=3)
    rng = np.random.default_rng(1)
    samples = 2000
    u = np.where(rng.integers(0, 2, samples // 5 + 1).repeat(5)[:samples] > 0, 0.2, -0.2)
    y = [plant.reset().position]
    for k in range(samples - 1):      # y(k + 1) after u(k) held over [t_k, t_k+1)
        y.append(plant.step(5.0 + u[k]).position)
    result = identify('ls', u, np.array(y), na=3, nb=3, integrator=True, refine=False)
    save_model(path, result.model, comment='PRBS least-squares fit for the fault tests')


@dataclass
class Loop:
    """The four loop processes, the observer and the model file of one test."""

    harness: ProcessHarness
    observer: Observer
    model_file: Path
    processes: dict[str, ManagedProcess]

    def start(self, script: str, **params: object) -> ManagedProcess:
        files = [self.model_file] if script in ('mrls_estimator', 'mvc_controller') else []
        process = self.harness.start(script, params={'use_sim_time': True, **params},
                                     params_files=files)
        self.processes[script] = process
        return process

    def sim_time(self) -> float:
        """Stamp of the newest joint_states [s of simulated time]."""
        states = self.observer.received('joint_states')
        return stamp_seconds(states[-1].message) if states else -1.0

    def wait_sim_time(self, t: float, timeout: float = 30.0) -> None:
        assert self.observer.wait_for(lambda: self.sim_time() >= t, timeout, poll=0.01), \
            f'simulated time stuck at {self.sim_time()} s\n' + self.harness.outputs()

    def missed_fraction(self) -> float:
        """Share of the 100 Hz periods the simulator missed (simulated vs wall time)."""
        states = self.observer.received('joint_states')
        wall = states[-1].time - states[0].time
        simulated = stamp_seconds(states[-1].message) - stamp_seconds(states[0].message)
        return max(0.0, 1.0 - simulated / wall) if wall > 0 else 0.0

    def samples(self, start: float, end: float) -> tuple[np.ndarray, np.ndarray]:
        """(stamps, positions) of joint_states with start <= stamp < end."""
        pairs = [(stamp_seconds(r.message), r.message.position[0])
                 for r in self.observer.received('joint_states')]
        pairs = [(t, y) for t, y in pairs if start <= t < end]
        return np.array([t for t, _ in pairs]), np.array([y for _, y in pairs])


def ladder(t: np.ndarray, step_times: list[float]) -> np.ndarray:
    return STEP_HEIGHT * np.sum(np.asarray(t)[:, None] >= np.asarray(step_times)[None, :],
                                axis=1)


def settled_error(loop: Loop, step_times: list[float], step: int, end: float) -> float:
    """Return max |y - r| [rad] from SETTLE_TIME after step ``step`` until ``end``."""
    t, y = loop.samples(step_times[step] + SETTLE_TIME, end)
    assert len(t) > 0.8 * (end - step_times[step] - SETTLE_TIME) / SAMPLE_TIME, \
        f'joint_states missing: {len(t)} samples'
    return float(np.max(np.abs(y - ladder(t, step_times))))


def controller_values(received: Received) -> dict[str, float]:
    """Return the labelled values of one ``controller_diagnostics`` message."""
    return labelled(received.message)


def wait_controlling(loop: Loop, since: float) -> dict[str, float]:
    """
    Wait until the controller acts on a reference and a model.

    Return the first ``controller_diagnostics`` values received since ``since`` (monotonic)
    with ``holding`` 0, plus ``delay``: the seconds from ``since`` until it arrived. Discovery
    of a (re)started process's peers takes 0.2 s or seconds, so a step scheduled before the
    controller has its reference would be judged while it still holds 5 V.
    """
    def first() -> Received | None:
        return next((r for r in loop.observer.received('controller_diagnostics', since)
                     if controller_values(r)['holding'] == 0.0), None)

    assert loop.observer.wait_for(lambda: first() is not None, START_TIMEOUT), \
        'the controller never left holding\n' + loop.harness.outputs()
    received = first()
    return {**controller_values(received), 'delay': received.time - since}
