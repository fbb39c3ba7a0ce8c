"""
The nodes' services, called over DDS as ``ros2 service call`` would.

``mrls_estimator``: ``~/save_model`` writes the current estimate as a model file that loads
back, ``~/reset`` returns the estimate to the model file's; ``mvc_controller``: ``~/hold``
holds the valve at 5 V and resumes the law. Each node runs as its console script.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest

from pam_identify.arx import ArxModel
from pam_identify.model_file import load_model, save_model
from process_harness import (Observer, ParameterClient, PControllerRun, ProcessHarness,
                             labelled, require_scripts, sample_state)

pytestmark = pytest.mark.ros

# The estimator starts from INITIAL; the samples come from PLANT (another gain and poles).
INITIAL = ArxModel(a=(-1.5, 0.6), b=(0.02, 0.01), noise_variance=1e-6)
PLANT = ArxModel(a=(-1.6, 0.68), b=(0.04, 0.03))


def test_estimator_saves_its_estimate_and_resets_to_the_model_file(tmp_path: Path) -> None:
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64, Float64MultiArray
    from std_srvs.srv import Trigger

    require_scripts('mrls_estimator')
    model_file = tmp_path / 'initial.yaml'
    save_model(model_file, INITIAL)
    with ProcessHarness(tmp_path) as harness, Observer(harness.domain_id) as observer:
        estimator = harness.start('mrls_estimator', params={'dead_zone': 0.0},
                                  params_files=[model_file])
        observer.subscribe('arx_params', Float64MultiArray)
        observer.subscribe('mrls_diagnostics', Float64MultiArray)
        states = observer.publisher('joint_states', JointState)
        applied = observer.publisher('valve_applied', Float64)
        save = observer.node.create_client(Trigger, '/mrls_estimator/save_model')
        reset = observer.node.create_client(Trigger, '/mrls_estimator/reset')
        parameters = ParameterClient(observer, 'mrls_estimator')
        assert observer.wait_for(lambda: states.get_subscription_count() > 0
                                 and applied.get_subscription_count() > 0
                                 and observer.node.count_publishers('/arx_params') > 0
                                 and observer.node.count_publishers('/mrls_diagnostics') > 0,
                                 timeout=20.0), harness.outputs()
        rng = np.random.default_rng(3)
        u = np.where(rng.integers(0, 2, 120).repeat(5) > 0, 0.5, -0.5)
        y = PLANT.simulate(u)
        step = [0]

        def feed(samples: int) -> None:
            """Send ``samples`` pairs: the voltage held over a period, then its sample."""
            since = time.monotonic()
            for _ in range(samples):
                k = step[0] = step[0] + 1
                applied.publish(Float64(data=5.0 + float(u[k - 1])))
                states.publish(sample_state(float(y[k]), k))
                time.sleep(0.005)
            assert observer.wait_for_messages('arx_params', samples // 2, timeout=20.0,
                                              since=since), harness.outputs()
            time.sleep(0.2)

        feed(300)
        assert observer.wait_for(lambda: labelled(
            observer.received('mrls_diagnostics')[-1].message)['updates'] > 100, 10.0)
        adapted = np.array(observer.received('arx_params')[-1].message.data)
        assert np.linalg.norm(adapted - INITIAL.parameter_vector()) > 0.05   # it moved

        refused = observer.call(save, Trigger.Request())
        assert not refused.success and 'save_model_file is empty' in refused.message
        target = tmp_path / 'adapted.yaml'
        assert parameters.set('save_model_file', str(target))[0]
        answer = observer.call(save, Trigger.Request())
        assert answer.success and str(target) in answer.message, answer.message
        saved = load_model(target)
        np.testing.assert_allclose(saved.parameter_vector(), adapted, atol=1e-9)
        assert (saved.delay, saved.integrator, saved.sample_time) == (0, False, 0.01)
        assert saved.covariance is not None and saved.noise_variance == pytest.approx(1e-6)
        assert np.all(np.linalg.eigvalsh(saved.covariance) > 0)
        assert 'estimated online by /mrls_estimator' in target.read_text()

        assert parameters.set('save_model_file', str(tmp_path / 'no_such_dir' / 'm.yaml'))[0]
        failed = observer.call(save, Trigger.Request())
        assert not failed.success and failed.message == (
            f'could not write {tmp_path}/no_such_dir/m.yaml: {tmp_path}/no_such_dir is no '
            'directory')
        assert parameters.set('save_model_file', str(tmp_path))[0]
        failed = observer.call(save, Trigger.Request())
        assert not failed.success and failed.message.endswith(': is a directory')

        updates = labelled(observer.received('mrls_diagnostics')[-1].message)['updates']
        answer = observer.call(reset, Trigger.Request())
        assert answer.success and ('restarted from the initial model (a1=-1.5, a2=0.6, '
                                   'b1=0.02, b2=0.01)') in answer.message, answer.message
        since = time.monotonic()
        feed(3)
        after = np.array(observer.received('arx_params', since=since)[0].message.data)
        # one update away from the model file's A (-1.5, 0.6), not the adapted (-1.6, 0.68)
        np.testing.assert_allclose(after[:2], INITIAL.a, atol=0.02)
        diagnostics = labelled(observer.received('mrls_diagnostics')[-1].message)
        assert diagnostics['updates'] >= updates and diagnostics['resets'] == 0
        assert parameters.set('save_model_file', str(target))[0]
        answer = observer.call(save, Trigger.Request())
        assert answer.success and 'updates since the last ~/reset' in answer.message
        assert estimator.alive(), harness.outputs()
    assert 'estimate restarted from the initial model' in estimator.output()


def test_controller_hold_service_holds_5_v_and_resumes(tmp_path: Path) -> None:
    from std_msgs.msg import Float64MultiArray
    from std_srvs.srv import SetBool

    require_scripts('mvc_controller')
    with ProcessHarness(tmp_path) as harness, Observer(harness.domain_id) as observer:
        run = PControllerRun(harness, observer, start_held=True)
        controller, feed = run.process, run.feed
        observer.subscribe('controller_diagnostics', Float64MultiArray)
        hold = observer.node.create_client(SetBool, '/mvc_controller/hold')
        assert observer.wait_for(lambda: run.matched() and observer.node.count_publishers(
            '/controller_diagnostics') > 0, timeout=20.0), harness.outputs()
        # best effort joint_states: the first samples can be lost while the process starts
        assert any(len(feed(20)) >= 10 for _ in range(10)), harness.outputs()
        assert all(v == 5.0 for v in feed(20))         # start_held
        answer = observer.call(hold, SetBool.Request(data=False))
        assert answer.success and answer.message == 'pid resumed from 5 V'
        running = feed(20)
        assert running[-1] > 5.05                      # 5 V + kp · 0.1 rad
        answer = observer.call(hold, SetBool.Request(data=True))
        assert answer.success and 'holding the valve at 5 V' in answer.message
        held = feed(20)
        assert all(v == 5.0 for v in held), held
        since = time.monotonic()
        feed(3)
        diagnostics = labelled(observer.received('controller_diagnostics', since=since)[-1]
                               .message)
        assert diagnostics['holding'] == 1.0
        again = observer.call(hold, SetBool.Request(data=True))
        assert again.success and again.message == 'already holding the valve at 5 V'
        answer = observer.call(hold, SetBool.Request(data=False))
        assert answer.success and answer.message == 'pid resumed from 5 V'
        resumed = feed(20)
        assert resumed[-1] == pytest.approx(running[-1], abs=1e-6)
        again = observer.call(hold, SetBool.Request(data=False))
        assert again.success and again.message == 'not held on request: running pid'
        assert math.isfinite(resumed[0]) and controller.alive(), harness.outputs()
    assert 'start_held: holding the valve at 5 V until ~/hold false' in controller.output()
    assert 'holding the valve at 5 V on request' in controller.output()
