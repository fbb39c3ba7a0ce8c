"""bag_recorder ended by a signal: the closing line without a failed /rosout publication."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_signal_closes_the_bag_without_logging_into_a_shut_down_context(sig, tmp_path,
                                                                        ros_subprocess_env):
    # The signal shuts the context down before the bag is closed: a logger call then also
    # tried /rosout and rcl printed "Failed to publish log message to rosout: publisher's
    # context is invalid" on every stop.
    bag = tmp_path / 'bag'
    process = subprocess.Popen(
        [str(Path(sys.executable).parent / 'bag_recorder'), '--ros-args', '-p',
         f'output:={bag}', '-p', 'topics:=[valve_command]', '-p', 'types:=[std_msgs/msg/Float64]'],
        env=ros_subprocess_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL, text=True)
    try:
        started = ['']
        while ' topic(s) into ' not in started[-1]:
            started.append(process.stderr.readline())
            assert started[-1], f'the recorder ended before recording: {started}'
        process.send_signal(sig)
        _, stderr = process.communicate(timeout=20.0)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    assert process.returncode == 0, stderr
    assert 'closed: 0 message(s)' in stderr, stderr
    assert 'rosout' not in stderr and 'Traceback' not in stderr, stderr
    assert (bag / 'metadata.yaml').is_file()
