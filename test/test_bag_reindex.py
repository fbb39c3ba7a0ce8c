"""A killed recorder loses at most flush_period of its bag; `pam_identify reindex` rebuilds it."""

from __future__ import annotations

import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from pam_identify import cli
from pam_identify.bag_io import BagError, read_identification_data
from pam_identify.bag_repair import flush_writer, reindex_bag
from process_harness import Observer, ProcessHarness, read_bag, script_path

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
STORAGES = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
FLOAT64 = 'std_msgs/msg/Float64'
JOINT_STATE = 'sensor_msgs/msg/JointState'
RATE = 100.0            # Hz, the loop's rate
FLUSH_PERIOD = 1.0      # s, the recorder's default
RECORD_SECONDS = 2.5    # s of publishing before the SIGKILL
IN_FLIGHT = 25          # messages beyond flush_period x rate: sent, not yet written (load)


def float64_cdr(value: float) -> bytes:
    return bytes(TYPESTORE.serialize_cdr(TYPESTORE.types[FLOAT64](data=value), FLOAT64))


def bag_values(bag: Path) -> dict[str, list[float]]:
    """Every topic's message values (Float64 data), read with rosbags' Reader, in log order."""
    out: dict[str, list[float]] = {}
    with Reader(bag) as reader:
        for connection, _, raw in reader.messages():
            out.setdefault(connection.topic, []).append(
                float(TYPESTORE.deserialize_cdr(raw, connection.msgtype).data))
    return out


def crashed_copy(bag: Path, target: Path) -> Path:
    """Copy the files a writer still open on ``bag`` has on disk now: what a SIGKILL leaves."""
    shutil.copytree(bag, target)
    return target


def open_writer(path: Path, storage: str) -> tuple[Writer, list]:
    writer = Writer(path, version=9, storage_plugin=STORAGES[storage])
    writer.open()
    return writer, [writer.add_connection(topic, FLOAT64, typestore=TYPESTORE)
                    for topic in ('/a', '/b')]


def write(writer: Writer, connections: list, first: int, last: int) -> None:
    """Messages first..last-1 on both topics, data = index, log time = index ms."""
    for k in range(first, last):
        for connection in connections:
            writer.write(connection, 1_000_000 * (k + 1), float64_cdr(float(k)))


@pytest.mark.parametrize('storage', STORAGES)
def test_flush_writer_puts_what_was_written_on_disk(storage: str, tmp_path: Path) -> None:
    # Guards the rosbags internals flush_writer uses: before it, a live writer has nothing
    # readable on disk; after it, everything written so far.
    writer, connections = open_writer(tmp_path / 'bag', storage)
    try:
        write(writer, connections, 0, 300)
        unflushed = reindex_bag(crashed_copy(tmp_path / 'bag', tmp_path / 'unflushed'))
        assert unflushed.message_count == 0
        flush_writer(writer)
        write(writer, connections, 300, 350)          # written after the flush: not on disk
        copy = crashed_copy(tmp_path / 'bag', tmp_path / 'killed')
        flush_writer(writer)
        write(writer, connections, 350, 400)
    finally:
        writer.close()
    result = reindex_bag(copy)
    assert result.topics == {('/a', FLOAT64): 300, ('/b', FLOAT64): 300}
    first_300, all_400 = list(map(float, range(300))), list(map(float, range(400)))
    assert bag_values(copy) == {'/a': first_300, '/b': first_300}
    assert bag_values(tmp_path / 'bag') == {'/a': all_400, '/b': all_400}


@pytest.mark.parametrize('storage', STORAGES)
def test_reindex_of_a_complete_bag_rebuilds_rosbags_own_metadata(storage: str,
                                                                 tmp_path: Path) -> None:
    writer, connections = open_writer(tmp_path / 'bag', storage)
    for first in range(0, 500, 100):                # several mcap chunks
        write(writer, connections, first, first + 100)
        flush_writer(writer)
    writer.close()
    meta = tmp_path / 'bag' / 'metadata.yaml'
    original = yaml.safe_load(meta.read_text())['rosbag2_bagfile_information']
    meta.unlink()
    result = reindex_bag(tmp_path / 'bag')
    rebuilt = yaml.safe_load(meta.read_text())['rosbag2_bagfile_information']
    assert result.repaired == {}                    # complete storage file left as it was
    for key in ('version', 'storage_identifier', 'relative_file_paths', 'duration',
                'starting_time', 'message_count', 'topics_with_message_count', 'files'):
        assert rebuilt[key] == original[key], key
    assert result.start_ns == 1_000_000 and result.duration_ns == 499_000_000


def test_truncated_mcap_keeps_every_whole_chunk(tmp_path: Path) -> None:
    writer, connections = open_writer(tmp_path / 'bag', 'mcap')
    ends = []                                       # file size after each flush: chunk ends
    for first in range(0, 1000, 100):
        write(writer, connections, first, first + 100)
        flush_writer(writer)
        ends.append(writer.storage.bio.tell())
    writer.close()
    full = (tmp_path / 'bag' / 'bag.mcap').read_bytes()
    rng = np.random.default_rng(7)
    cuts = sorted(set(rng.integers(0, ends[-1] + 1, 25).tolist()) | {ends[0], ends[3] - 1})
    for i, cut in enumerate(cuts):
        bag = tmp_path / f'cut{i}'
        bag.mkdir()
        zeros = bytes(4096 * (i % 2))               # odd cases: a zero-filled tail (power loss)
        (bag / 'bag.mcap').write_bytes(full[:cut] + zeros)
        with pytest.raises(BagError, match='no metadata.yaml.*pam_identify reindex'):
            read_identification_data(bag)
        result = reindex_bag(bag)
        # rosbags writes each chunk's message index (two channels, 100 entries each) after it
        whole = 100 * sum(1 for end in ends if end - 2 * (9 + 6 + 16 * 100) <= cut)
        expected = list(map(float, range(whole)))
        got = bag_values(bag) if whole else {}
        assert got == ({'/a': expected, '/b': expected} if whole else {}), (cut, result)
        assert result.message_count == 2 * whole
        assert reindex_bag(bag).repaired == {}      # a second reindex finds it whole


def test_killed_mcap_with_log_times_going_back_reads_back_in_time_order(tmp_path: Path) -> None:
    """
    A recorder takes its topics' queues in turn, so log times go back now and then in the file.

    rosbags reads an mcap file without a summary only when its log times never go back
    ("Unindexed MCAP messages are not in timestamp order"): reindex indexes the chunks, and
    every message reads back, in log-time order.
    """
    writer, connections = open_writer(tmp_path / 'bag', 'mcap')
    for first in range(0, 300, 100):
        for k in range(first, first + 100):         # /b's message published 0.5 ms before /a's
            writer.write(connections[0], 1_000_000 * (k + 1), float64_cdr(float(k)))
            writer.write(connections[1], 1_000_000 * (k + 1) - 500_000, float64_cdr(float(k)))
        flush_writer(writer)
    bag = crashed_copy(tmp_path / 'bag', tmp_path / 'killed')
    writer.close()
    result = reindex_bag(bag)
    assert result.repaired['bag.mcap'].startswith('indexed, footer written'), result.repaired
    expected = list(map(float, range(300)))
    assert bag_values(bag) == {'/a': expected, '/b': expected}
    with Reader(bag) as reader:
        times = [t for _, t, _ in reader.messages()]
    assert len(times) == 600 and times == sorted(times)
    assert reindex_bag(bag).repaired == {}          # a second reindex finds it whole


def test_reindex_refuses_what_is_not_a_bag(tmp_path: Path, capsys) -> None:
    (tmp_path / 'empty').mkdir()
    mixed = tmp_path / 'mixed'
    mixed.mkdir()
    (mixed / 'a.mcap').write_bytes(b'')
    (mixed / 'b.db3').write_bytes(b'')
    garbage = tmp_path / 'garbage'
    garbage.mkdir()
    (garbage / 'garbage.mcap').write_bytes(b'this is no mcap file at all')
    cases = {tmp_path / 'nowhere': 'no such file', tmp_path / 'empty': 'no .mcap or .db3',
             mixed: 'both .mcap and .db3', garbage: 'not an mcap file'}
    for bag, reason in cases.items():
        with pytest.raises(BagError, match=reason):
            reindex_bag(bag)
        assert cli.main(['reindex', str(bag)]) == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and reason in lines[0] and 'reindex' in lines[0], lines
        assert not (bag / 'metadata.yaml').exists()


@pytest.mark.parametrize('storage', STORAGES)
def test_reindex_refuses_a_file_still_open_for_writing(storage: str, tmp_path: Path,
                                                       capsys) -> None:
    writer, connections = open_writer(tmp_path / 'bag', storage)
    try:
        write(writer, connections, 0, 100)
        flush_writer(writer)
        bag = crashed_copy(tmp_path / 'bag', tmp_path / 'killed')
    finally:
        writer.close()
    (file,) = [p for p in bag.iterdir() if p.suffix in ('.mcap', '.db3')]
    before = file.read_bytes()
    holder = subprocess.Popen(         # a recorder still running: the file open for appending
        [sys.executable, '-c', 'import sys; f = open(sys.argv[1], "ab"); print("open", '
         'flush=True); sys.stdin.read()', str(file)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline() == 'open\n'
        with file.open('rb'):          # a reader does not count
            with pytest.raises(BagError, match=f'still open for writing by process '
                                               f'{holder.pid} .*recorder has exited'):
                reindex_bag(bag)
            assert cli.main(['reindex', str(bag)]) == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and 'still open for writing' in lines[0], lines
        assert file.read_bytes() == before and not (bag / 'metadata.yaml').exists()
    finally:
        holder.stdin.close()
        holder.wait(timeout=10.0)
    assert holder.returncode == 0
    assert reindex_bag(bag).topics == {('/a', FLOAT64): 100, ('/b', FLOAT64): 100}
    assert bag_values(bag) == {'/a': list(map(float, range(100))),
                               '/b': list(map(float, range(100)))}


def test_reindex_counts_a_topic_recorded_with_two_types_apart(tmp_path: Path) -> None:
    int32 = 'std_msgs/msg/Int32'
    writer = Writer(tmp_path / 'bag', version=9, storage_plugin=STORAGES['mcap'])
    writer.open()
    as_float = writer.add_connection('/a', FLOAT64, typestore=TYPESTORE)
    as_int = writer.add_connection('/a', int32, typestore=TYPESTORE)
    for k in range(30):
        writer.write(as_float, 1_000_000 * (k + 1), float64_cdr(float(k)))
    for k in range(30, 40):
        writer.write(as_int, 1_000_000 * (k + 1), bytes(TYPESTORE.serialize_cdr(
            TYPESTORE.types[int32](data=k), int32)))
    writer.close()
    (tmp_path / 'bag' / 'metadata.yaml').unlink()
    result = reindex_bag(tmp_path / 'bag')
    assert result.topics == {('/a', FLOAT64): 30, ('/a', int32): 10}
    assert f'/a [{FLOAT64}] 30, /a [{int32}] 10' in result.summary()


def record_and_kill(tmp_path: Path, storage: str) -> tuple[Path, dict[str, int]]:
    """
    Run the bag_recorder process on two 100 Hz topics, SIGKILL it RECORD_SECONDS in.

    Returns the bag and, per topic, how many messages were published before the kill
    (message k carries the value k).
    """
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    bag = tmp_path / 'bag'
    with ProcessHarness(tmp_path) as harness, Observer(harness.domain_id) as observer:
        recorder = harness.start('bag_recorder', params={
            'output': str(bag), 'storage': storage, 'flush_period': FLUSH_PERIOD,
            'topics': ['valve_command', 'joint_states'], 'types': [FLOAT64, JOINT_STATE],
            'optional_topics': ['never_published']})
        commands = observer.publisher('valve_command', Float64, depth=1000)
        states = observer.publisher('joint_states', JointState, depth=1000)
        assert observer.wait_for(lambda: commands.get_subscription_count() == 1
                                 and states.get_subscription_count() == 1, 30.0), \
            harness.outputs()
        sent = 0
        start = time.monotonic()
        while time.monotonic() - start < RECORD_SECONDS:
            commands.publish(Float64(data=float(sent)))
            states.publish(JointState(name=['pam_joint'], position=[float(sent)]))
            sent += 1
            time.sleep(max(0.0, start + sent / RATE - time.monotonic()))
        recorder.send(signal.SIGKILL)            # while publishing: some of it not flushed
        assert recorder.popen.wait(timeout=10.0) == -signal.SIGKILL
    assert not (bag / 'metadata.yaml').exists()
    return bag, {'/valve_command': sent, '/joint_states': sent}


@pytest.mark.ros
@pytest.mark.parametrize('storage', STORAGES)
def test_sigkilled_recorder_loses_at_most_flush_period(storage: str, tmp_path: Path,
                                                       capsys) -> None:
    bag, sent = record_and_kill(tmp_path, storage)
    # Before reindex: the identification says in one line what is wrong and what to run.
    assert cli.main([str(bag), '--method', 'ls', '--quiet']) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and 'no metadata.yaml' in lines[0] and \
        f'pam_identify reindex {bag}' in lines[0], lines
    # Reindex with the console script a user would run.
    done = subprocess.run([str(script_path('pam_identify')), 'reindex', str(bag)],
                          capture_output=True, text=True, timeout=60.0)
    assert done.returncode == 0 and done.stdout.startswith(f'{bag}: metadata.yaml rebuilt'), \
        done.stdout + done.stderr
    recorded = read_bag(bag)
    with Reader(bag) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
    assert types == {'/valve_command': FLOAT64, '/joint_states': JOINT_STATE}
    got = {'/valve_command': [m.data for _, m in recorded['/valve_command']],
           '/joint_states': [m.position[0] for _, m in recorded['/joint_states']]}
    for topic, count in sent.items():
        recovered = len(got[topic])
        assert got[topic] == list(map(float, range(recovered))), f'{topic}: gaps or disorder'
        assert count - recovered <= FLUSH_PERIOD * RATE + IN_FLIGHT, \
            f'{topic}: {recovered} of {count} recovered ({storage})'
        log_times = [t for t, _ in recorded[topic]]
        assert log_times == sorted(log_times)
    print(f'{storage}: recovered {len(got["/valve_command"])} / {sent["/valve_command"]} '
          f'valve_command, {len(got["/joint_states"])} / {sent["/joint_states"]} joint_states')
