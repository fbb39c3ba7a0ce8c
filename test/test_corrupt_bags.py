"""
``pam_identify`` on 50 corrupted bags: one error line and exit 2, never a traceback or a hang.

One good bag per storage (mcap, sqlite3) is written with rosbags from a seeded PRBS run of a
known ARX system; seeded copies are then truncated at random offsets, have random bytes flipped,
lose or garble ``metadata.yaml``, or lose their storage file. A flip that only changes sample
values can leave a bag that is still valid; that case must then identify cleanly (exit 0, a
finite model written), so every outcome is one of the two and never anything else.
"""

from __future__ import annotations

import shutil
import signal
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np
import pytest

from process_harness import ProcessHarness, require_scripts

cli = pytest.importorskip('pam_identify.cli', reason='pam_identify/cli.py not landed yet')

SAMPLE_TIME = 0.01  # s
SAMPLES = 600
CALL_TIMEOUT = 30.0  # s per in-process call; a hang fails the test
SUBPROCESS_TIMEOUT = 60.0  # s per subprocess call
CASES_PER_STORAGE = 25
SUBPROCESS_CASES = (0, 7, 13, 26, 33, 45)  # indices run as a real process, the rest in-process


def write_good_bag(path: Path, storage: str) -> None:
    """Record a short PRBS experiment of a 2nd-order ARX plant, recorded as the loop records it."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    joint_state = store.types['sensor_msgs/msg/JointState']
    header = store.types['std_msgs/msg/Header']
    stamp_type = store.types['builtin_interfaces/msg/Time']
    float64 = store.types['std_msgs/msg/Float64']
    rng = np.random.default_rng(5)
    bits = rng.integers(0, 2, SAMPLES // 5).repeat(5)[:SAMPLES]
    voltage = 5.0 + np.where(bits > 0, 0.2, -0.2)
    y = np.zeros(SAMPLES)
    for k in range(2, SAMPLES):
        y[k] = 1.6 * y[k - 1] - 0.64 * y[k - 2] + 0.02 * (voltage[k - 1] - 5.0)
    y += rng.normal(0.0, 1e-4, SAMPLES)
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        states = writer.add_connection('/joint_states', joint_state.__msgtype__, typestore=store)
        commands = writer.add_connection('/valve_command', float64.__msgtype__, typestore=store)
        applied = writer.add_connection('/valve_applied', float64.__msgtype__, typestore=store)
        for k in range(SAMPLES):
            t_ns = 1_000_000_000 + k * int(SAMPLE_TIME * 1e9)
            stamp = stamp_type(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)
            message = joint_state(header=header(stamp=stamp, frame_id='pam_joint_link'),
                                  name=['pam_joint'], position=np.array([y[k]]),
                                  velocity=np.array([0.0]), effort=np.array([0.0]))
            writer.write(states, t_ns, store.serialize_cdr(message, joint_state.__msgtype__))
            volts = store.serialize_cdr(float64(data=float(voltage[k])), float64.__msgtype__)
            writer.write(commands, t_ns + 100_000, volts)
            writer.write(applied, t_ns + 200_000, volts)


def storage_file(bag: Path) -> Path:
    return next(p for p in bag.iterdir() if p.suffix in ('.mcap', '.db3'))


@dataclass(frozen=True)
class Case:
    index: int
    storage: str
    kind: str
    detail: str

    def __str__(self) -> str:
        return f'{self.index:02d}-{self.storage}-{self.kind}-{self.detail}'


def corrupt(good: Path, target: Path, kind: str, rng: np.random.Generator) -> str:
    """Copy ``good`` to ``target`` and damage it in the way ``kind`` names; describe the damage."""
    shutil.copytree(good, target)
    data_path = storage_file(target)
    meta_path = target / 'metadata.yaml'
    if kind == 'truncate':
        size = data_path.stat().st_size
        offset = int(rng.integers(0, size))
        with open(data_path, 'r+b') as handle:
            handle.truncate(offset)
        return f'{data_path.name} cut at {offset} of {size} bytes'
    if kind == 'flip':
        raw = bytearray(data_path.read_bytes())
        count = int(rng.choice([1, 8, 64, 512, 4096]))
        positions = rng.integers(0, len(raw), count)
        for position in positions:
            raw[position] ^= int(rng.integers(1, 256))
        data_path.write_bytes(bytes(raw))
        return f'{count} bytes of {data_path.name} flipped (first at {int(positions[0])})'
    if kind == 'no-metadata':
        meta_path.unlink()
        return 'metadata.yaml removed'
    if kind == 'metadata-truncated':
        text = meta_path.read_bytes()
        offset = int(rng.integers(0, len(text)))
        meta_path.write_bytes(text[:offset])
        return f'metadata.yaml cut at {offset} of {len(text)} bytes'
    if kind == 'metadata-flip':
        raw = bytearray(meta_path.read_bytes())
        positions = rng.integers(0, len(raw), 16)
        for position in positions:
            raw[position] = int(rng.integers(0, 256))
        meta_path.write_bytes(bytes(raw))
        return '16 bytes of metadata.yaml replaced'
    if kind == 'no-storage-file':
        data_path.unlink()
        return f'{data_path.name} removed'
    raise AssertionError(kind)


# 25 damages per storage: 10 truncations, 9 flips of 1..4096 bytes, 6 to the metadata/layout.
KINDS = (['truncate'] * 10 + ['flip'] * 9 + ['no-metadata', 'metadata-truncated',
         'metadata-truncated', 'metadata-flip', 'metadata-flip', 'no-storage-file'])


@pytest.fixture(scope='module')
def corrupted(tmp_path_factory: pytest.TempPathFactory) -> Iterator[list[tuple[Case, Path]]]:
    root = tmp_path_factory.mktemp('corrupt_bags')
    rng = np.random.default_rng(20261214)
    cases = []
    index = 0
    for storage in ('mcap', 'sqlite3'):
        good = root / f'good_{storage}'
        write_good_bag(good, storage)
        for kind in KINDS:
            target = root / f'bag_{index:02d}'
            detail = corrupt(good, target, kind, rng)
            cases.append((Case(index, storage, kind, detail), target))
            index += 1
    assert len(cases) == 2 * CASES_PER_STORAGE
    yield cases


class _Hang(Exception):
    pass


def _alarm(signum: int, frame: object) -> None:
    raise _Hang()


def run_in_process(bag: Path, out: Path, capsys: pytest.CaptureFixture) -> tuple[int, str]:
    """``pam_identify BAG --method ls --out OUT`` via ``cli.main``; (exit code, stderr)."""
    previous = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, CALL_TIMEOUT)
    try:
        code = cli.main([str(bag), '--method', 'ls', '--out', str(out)])
    except SystemExit as exit_:
        code = exit_.code
    except _Hang:
        pytest.fail(f'pam_identify did not return within {CALL_TIMEOUT} s on {bag}')
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
    code = 0 if code is None else code
    return int(code), capsys.readouterr().err


def check_outcome(case: Case, code: int, stderr: str, out: Path) -> str:
    """Exit 2 with one line (nothing written), or exit 0 with a finite model; the outcome."""
    from pam_identify.model_file import load_model

    assert 'Traceback' not in stderr, f'{case}: traceback\n{stderr}'
    if code == 0:
        assert case.kind == 'flip', f'{case}: a structurally damaged bag identified as whole'
        model = load_model(out)
        assert np.all(np.isfinite(model.parameter_vector(with_offset=True))), str(case)
        return 'identified'
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert code == 2, f'{case}: exit {code}, stderr {stderr!r}'
    assert len(lines) == 1, f'{case}: expected one error line, got {lines!r}'
    assert not out.exists(), f'{case}: {out} written despite the error'
    return 'refused'


def test_good_bags_identify(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """The uncorrupted bags identify (so a refusal below is the damage, not the bag)."""
    for storage in ('mcap', 'sqlite3'):
        bag = tmp_path / storage
        write_good_bag(bag, storage)
        out = tmp_path / f'{storage}.yaml'
        code, stderr = run_in_process(bag, out, capsys)
        assert code == 0, f'{storage}: exit {code}\n{stderr}'
        assert out.exists()


def test_corrupted_bags_fail_cleanly(corrupted: list[tuple[Case, Path]], tmp_path: Path,
                                     capsys: pytest.CaptureFixture) -> None:
    outcomes: dict[str, list[str]] = {'identified': [], 'refused': []}
    in_process = [(case, bag) for case, bag in corrupted if case.index not in SUBPROCESS_CASES]
    for case, bag in in_process:
        out = tmp_path / f'{case.index:02d}.yaml'
        code, stderr = run_in_process(bag, out, capsys)
        outcomes[check_outcome(case, code, stderr, out)].append(str(case))
    print(f"in-process: {len(outcomes['refused'])} refused, "
          f"{len(outcomes['identified'])} identified (byte flips that left a valid bag: "
          f"{outcomes['identified']})")


def test_corrupted_bags_as_processes(corrupted: list[tuple[Case, Path]],
                                     tmp_path: Path) -> None:
    require_scripts('pam_identify')
    with ProcessHarness(tmp_path) as harness:
        for case, bag in corrupted:
            if case.index not in SUBPROCESS_CASES:
                continue
            out = tmp_path / f'{case.index:02d}.yaml'
            process = harness.start('pam_identify', str(bag), '--method', 'ls',
                                    '--out', str(out))
            try:
                code = process.popen.wait(timeout=SUBPROCESS_TIMEOUT)
            except subprocess.TimeoutExpired:
                pytest.fail(f'{case}: pam_identify hung for {SUBPROCESS_TIMEOUT} s')
            check_outcome(case, code, process.stderr_path.read_text(), out)
