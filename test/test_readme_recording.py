"""README's by-hand recording (three processes over DDS) identifies the in-process model."""

from __future__ import annotations

import dataclasses
import signal
import subprocess
from pathlib import Path

import numpy as np
import pytest

from pam_identify.bag_io import read_identification_data
from pam_identify.identification import identify

pytestmark = pytest.mark.ros

DURATION = 8.0      # s simulated (README: 40 s); lockstep runs it in about a second
TS_NS = 10_000_000


def record_by_hand(bag: Path, env: dict, logs: Path) -> str:
    """Run README step 1's three nodes (seed 1, as the scenario), return joint_sim's log."""
    started = []

    def start(name: str, *arguments: str) -> subprocess.Popen:
        log = (logs / f'{name}.log').open('w')
        started.append(subprocess.Popen([name, '--ros-args', *arguments], env=env,
                                        stdout=log, stderr=subprocess.STDOUT))
        return started[-1]

    try:
        recorder = start('bag_recorder', '-p', f'output:={bag}', '-p', 'use_sim_time:=true')
        generator = start('trajectory_generator', '-p', 'mode:=prbs', '-p',
                          'prbs_bit_time:=0.06', '-p', 'use_sim_time:=true')
        sim = start('joint_sim', '-p', 'mode:=lockstep', '-p', f'duration:={DURATION}',
                    '-p', 'start_subscribers:=2', '-p', 'start_recorders:=1',
                    '-p', 'start_settle:=3.5', '-p', 'seed:=1')
        assert sim.wait(timeout=60) == 0, (logs / 'joint_sim.log').read_text()
        for process in (recorder, generator):
            process.send_signal(signal.SIGINT)
        for process in (recorder, generator):
            assert process.wait(timeout=20) == 0, (logs / f'{process.args[0]}.log').read_text()
    finally:
        for process in started:
            if process.poll() is None:
                process.kill()
                process.wait()
    return (logs / 'joint_sim.log').read_text()


def test_three_process_recording_identifies_the_in_process_model(tmp_path, isolated_ros):
    from pam_control.experiment import run_scenario
    from pam_control.scenario import find_scenario

    from test_bag_recorder_node import read_bag

    by_hand = tmp_path / 'prbs_bag'
    sim_log = record_by_hand(by_hand, isolated_ros.env, tmp_path)
    assert 'lockstep_timeouts=0' in sim_log, sim_log
    scenario = dataclasses.replace(find_scenario('prbs_identification'), duration=DURATION)
    run_scenario(scenario, output_dir=tmp_path / 'in_process')
    in_process = tmp_path / 'in_process' / 'bag'

    samples = round(DURATION * 1e9 / TS_NS) + 1
    grid = [k * TS_NS for k in range(samples)]
    hand, reference = read_bag(by_hand), read_bag(in_process)
    # Every message from t = 0, each logged at the simulated time it was published in.
    for topic in ('/joint_states', '/valve_command', '/valve_applied', '/load_torque',
                  '/muscle_pressure/agonist', '/muscle_pressure/antagonist'):
        expected = grid[:-1] if topic == '/valve_applied' else grid
        assert [t for t, _ in hand[topic]] == expected, topic
        assert len(reference[topic]) == len(expected), topic
    assert [m.data for _, m in hand['/valve_applied']] == \
        [m.data for _, m in reference['/valve_applied']]

    for input_topic in ('valve_command', 'valve_applied'):
        a = read_identification_data(by_hand, input_topic=input_topic)
        b = read_identification_data(in_process, input_topic=input_topic)
        assert a.samples == b.samples == samples and a.dropped_leading == 0
        np.testing.assert_array_equal(a.y, b.y)
        np.testing.assert_array_equal(a.u, b.u)     # u(k) the voltage held over [t_k, t_k+1)
    mga = [identify('mga', d.u, d.y, seed=1) for d in (a, b)]
    ls = [identify('ls', d.u, d.y, na=3, nb=3, integrator=True) for d in (a, b)]
    assert mga[0].model.delay == mga[1].model.delay >= 3
    assert mga[0].fitness == pytest.approx(mga[1].fitness) and mga[0].fitness > 70.0
    assert mga[0].mse == pytest.approx(mga[1].mse)
    np.testing.assert_allclose(ls[0].model.b, ls[1].model.b, rtol=1e-12)
