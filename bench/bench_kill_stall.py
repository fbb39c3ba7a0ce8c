"""
How long a SIGKILLed subscriber stalls joint_sim (Fast DDS shared-memory port locks).

    python bench/bench_kill_stall.py [--kills 30]

joint_sim runs in realtime at 100 Hz and publishes ``/clock``, as in the fault tests; a
``trajectory_generator`` in mode ``prbs`` on simulated time (a ``joint_states`` and ``/clock``
subscriber) is started, left running 2.0-2.4 s and SIGKILLed, ``--kills`` times. An observer
in this process takes every ``joint_states`` and measures the longest gap between two of them
in the 2 s after each kill, beside the same figure over the 2 s before it (the baseline,
measured in the same run). A subscriber killed while it holds the lock of one
of its shared-memory ports makes every publish to that port wait for Fast DDS's lock timeout
(about 1 s): joint_sim's publish, its timer and its simulated time stand still meanwhile.
``py-spy dump --native --pid PID`` on joint_sim during a stall shows it in
``boost::interprocess::interprocess_mutex::lock`` under ``SharedMemManager::Port::try_push``.

All processes, this one too, run on loopback in a domain of their own
(test/process_harness.py); the Fast DDS shared-memory segments the killed processes leave are
removed at the end.
"""

from __future__ import annotations

import argparse
import signal
import sys
import tempfile
import time
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO_ROOT / 'test'))

from process_harness import Observer, ProcessHarness  # noqa: E402

WINDOW = 2.0           # s before and after each kill
STALL = 0.1            # s: a gap of 10 periods or more is a stall
START_TIMEOUT = 60.0   # s for joint_sim's first state


def longest_gap(arrivals: list[float], start: float, end: float) -> float:
    """Return the longest time [s] without a message within [start, end]."""
    inside = [start] + [t for t in arrivals if start <= t <= end] + [end]
    return max(b - a for a, b in zip(inside, inside[1:]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--kills', type=int, default=30, help='subscribers to kill (default 30)')
    args = parser.parse_args()
    if args.kills < 1:
        parser.error('--kills must be at least 1')
    from sensor_msgs.msg import JointState

    from pam_sim.ros_common import prepare_ros_environment

    prepare_ros_environment()       # this process's observer on loopback too
    with tempfile.TemporaryDirectory(prefix='pam_bench_kill_') as folder, \
            ProcessHarness(Path(folder)) as harness, \
            Observer(harness.domain_id, name='kill_stall_observer') as observer:
        observer.subscribe('joint_states', JointState)
        harness.start('joint_sim', params={'mode': 'realtime', 'use_sim_time': True})
        if not observer.wait_for_messages('joint_states', timeout=START_TIMEOUT):
            sys.exit('joint_sim published no joint_states:\n' + harness.outputs())
        print(f'domain {harness.domain_id}: joint_sim realtime 100 Hz, {args.kills} kills',
              flush=True)
        before, after = [], []
        for kill in range(args.kills):
            victim = harness.start('trajectory_generator',
                                   params={'mode': 'prbs', 'use_sim_time': True})
            time.sleep(WINDOW + (kill % 5) * 0.1)
            killed_at = time.monotonic()
            victim.stop(signal.SIGKILL)
            time.sleep(WINDOW)
            arrivals = [r.time for r in
                        observer.received('joint_states', since=killed_at - WINDOW)]
            before.append(longest_gap(arrivals, killed_at - WINDOW, killed_at))
            after.append(longest_gap(arrivals, killed_at, killed_at + WINDOW))
            if after[-1] >= STALL:
                print(f'  kill {kill + 1}: joint_states silent {after[-1]:.2f} s', flush=True)
    stalls = [gap for gap in after if gap >= STALL]
    print(f'longest gap in the {WINDOW:g} s before a kill (baseline): '
          f'max {max(before) * 1e3:.0f} ms')
    print(f'longest gap in the {WINDOW:g} s after a kill: max {max(after) * 1e3:.0f} ms '
          f'({max(after) / max(before):.1f}x the baseline)')
    print(f'stalls of {STALL * 1e3:.0f} ms or more: {len(stalls)} of {args.kills} kills'
          + (f', {min(stalls):.2f}-{max(stalls):.2f} s' if stalls else ''))


if __name__ == '__main__':
    main()
