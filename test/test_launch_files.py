"""
The XML launch files in ``launch/``: what they start, and that it runs.

``ros2 launch`` is not installable here (``launch_subset``): each file is evaluated into the
command lines launch_ros builds, and those processes are started as the console scripts over
real DDS — the identification launch records a bag that identifies, the loop launch tracks.
"""

from __future__ import annotations

import math
import signal
import subprocess
from pathlib import Path

import pytest
import yaml

from launch_subset import LaunchFile, LaunchFileError
from loop_processes import (LOOP_SCRIPTS, START_TIMEOUT, Loop, judge_tracking, settled_error,
                            wait_controlling)
from process_harness import (Observer, ProcessHarness, read_bag, require_scripts,
                             script_path, stamp_seconds)

REPO_ROOT = Path(__file__).resolve().parents[1]
PACKAGE = 'pam_manipulator'
LAUNCH_DIR = REPO_ROOT / 'launch'
#: $(find-pkg-share pam_manipulator): the source tree, laid out as the share directory is
#: (setup.py's data_files; test_colcon_build checks the installed copy).
SHARES = {PACKAGE: REPO_ROOT}
LOOP = LAUNCH_DIR / 'pam_loop.launch.xml'
IDENTIFICATION = LAUNCH_DIR / 'pam_identification.launch.xml'
LADDER_STEPS = [5.0, 10.0, 15.0]   # params/trajectory_generator.yaml, the paper's Figure 10


def console_scripts() -> set[str]:
    setup = (REPO_ROOT / 'setup.py').read_text()
    return {line.split('=')[0].strip(' \'"') for line in setup.splitlines()
            if '= pam_' in line and ':main' in line}


def launch_files() -> list[Path]:
    return sorted(LAUNCH_DIR.glob('*.launch.xml'))


def test_there_are_launch_files_for_the_loop_and_the_identification_run():
    assert {LOOP, IDENTIFICATION} <= set(launch_files())


@pytest.mark.parametrize('path', launch_files(), ids=lambda p: p.name)
def test_every_node_is_one_of_the_package_executables_with_its_parameter_file(path):
    launch = LaunchFile(path, SHARES)
    for name, default in launch.declared().items():
        assert default is not None, f'{name}: every argument has a default'
    descriptions = {arg.get('name'): arg.get('description') for arg in launch.root.iter('arg')}
    assert all(descriptions.values()), f'an argument without description: {descriptions}'
    scripts = console_scripts()
    for node in launch.nodes():
        assert node.package == PACKAGE and node.executable in scripts, node
        # params/<node>.yaml key on the node name (trajectory_generator:, /**/mvc_controller:)
        assert node.name == node.executable, node
        files = [p for p in node.params if isinstance(p, Path)]
        assert REPO_ROOT / 'params' / f'{node.executable}.yaml' in files, node
        assert all(p.is_file() for p in files), files


def test_loop_launch_arguments_reach_the_nodes(tmp_path):
    launch = LaunchFile(LOOP, SHARES)
    default = {node.executable: node for node in launch.nodes()}
    assert set(default) == set(LOOP_SCRIPTS), 'simulated by default, no recorder'
    assert default['joint_sim'].on_exit_shutdown, 'the clock gone, the loop ends'
    inline = {name: {k: v for p in node.params if isinstance(p, dict) for k, v in p.items()}
              for name, node in default.items()}
    assert inline['mvc_controller'] == {'law': 'gpc', 'adaptive': True, 'start_held': False,
                                        'use_sim_time': True}
    assert inline['joint_sim'] == {'mode': 'realtime', 'use_sim_time': True}
    model = REPO_ROOT / 'params' / 'models' / 'sim_joint_gpc.yaml'
    for name in ('mrls_estimator', 'mvc_controller'):
        assert default[name].params[:2] == [REPO_ROOT / 'params' / f'{name}.yaml', model]

    model = tmp_path / 'model.yaml'
    model.write_text((REPO_ROOT / 'params' / 'models' / 'sim_joint_gpc.yaml').read_text())
    real = {node.executable: node for node in launch.nodes(
        simulate='false', record='true', law='pid', adaptive='false', namespace='pam',
        model=str(model), start_held='true')}
    assert set(real) == set(LOOP_SCRIPTS) - {'joint_sim'} | {'bag_recorder'}
    controller = real['mvc_controller']
    assert {'law': 'pid'} in controller.params and {'adaptive': False} in controller.params
    assert {'start_held': True} in controller.params
    assert model in controller.params
    assert all({'use_sim_time': False} in node.params for node in real.values())
    arguments = controller.ros_arguments(tmp_path)
    assert arguments[:4] == ['-r', '__node:=mvc_controller', '-r', '__ns:=/pam']
    written = [yaml.safe_load(Path(a).read_text()) for a in arguments[5::2]
               if Path(a).parent == tmp_path]
    assert {'/**': {'ros__parameters': {'law': 'pid'}}} in written


def test_a_model_path_that_is_no_file_is_dropped_with_a_warning_as_launch_does(tmp_path):
    launch = LaunchFile(LOOP, SHARES)
    nodes = {n.executable: n for n in launch.nodes(model=str(tmp_path / 'typo.yaml'))}
    assert all(tmp_path / 'typo.yaml' not in n.params for n in nodes.values())
    assert sorted(w.split(':')[0] for w in launch.warnings) == ['mrls_estimator',
                                                                'mvc_controller']


@pytest.mark.parametrize('path, argument, value', [
    (LOOP, 'simulate', '1'), (LOOP, 'law', 'lqr'), (LOOP, 'trajectory', 'prbs'),
    (LOOP, 'record', 'yes'), (LOOP, 'start_held', 'on'), (IDENTIFICATION, 'storage', 'rosbag'),
])
def test_an_argument_outside_its_choices_is_refused(path, argument, value):
    """simulate:=1 would pass an if= test but reach use_sim_time as an int: refused first."""
    with pytest.raises(LaunchFileError, match=f'{argument}:=.* is not one of'):
        LaunchFile(path, SHARES).nodes(**{argument: value})


def test_identification_launch_ends_with_the_simulator():
    launch = LaunchFile(IDENTIFICATION, SHARES)
    nodes = {node.executable: node for node in launch.nodes(bag='b')}
    assert set(nodes) == {'bag_recorder', 'trajectory_generator', 'joint_sim'}
    assert nodes['joint_sim'].on_exit_shutdown and nodes['bag_recorder'].on_exit_shutdown
    assert launch.declared()['sigkill_timeout'] == '15.0'   # launch's SIGKILL waits for the bag
    assert {'mode': 'lockstep'} in nodes['joint_sim'].params
    assert {'mode': 'prbs'} in nodes['trajectory_generator'].params
    assert {'output': 'b'} in nodes['bag_recorder'].params
    assert 'joint_sim' not in {node.executable for node in launch.nodes(simulate='false')}


def test_the_subset_refuses_what_it_does_not_evaluate(tmp_path):
    odd = tmp_path / 'odd.launch.xml'
    odd.write_text('<launch><arg name="a" default="x" description="d"/>'
                   '<node pkg="p" exec="e" name="e" if="$(var a)"/></launch>')
    with pytest.raises(LaunchFileError, match='not a boolean'):
        LaunchFile(odd, SHARES).nodes()
    with pytest.raises(LaunchFileError, match='no argument'):
        LaunchFile(odd, SHARES).nodes(b='1')
    odd.write_text('<launch><group><node pkg="p" exec="e" name="e"/></group></launch>')
    with pytest.raises(LaunchFileError, match='<group>'):
        LaunchFile(odd, SHARES)
    odd.write_text('<launch><node pkg="p" exec="e" name="e"><param name="x" value=""/></node>'
                   '</launch>')
    with pytest.raises(LaunchFileError, match='empty'):
        LaunchFile(odd, SHARES).nodes()


def start_launched(harness: ProcessHarness, launch: LaunchFile, scratch: Path,
                   **arguments: str) -> dict[str, object]:
    """Start every node of ``launch`` as ``ros2 launch`` would, in the file's order."""
    scratch.mkdir(exist_ok=True)
    return {node.executable: harness.start(node.executable,
                                           ros_args=node.ros_arguments(scratch))
            for node in launch.nodes(**arguments)}


def assert_no_ignored_parameter(harness: ProcessHarness) -> None:
    outputs = harness.outputs()
    assert 'is ignored' not in outputs and 'Traceback' not in outputs, outputs


@pytest.mark.ros
def test_identification_launch_records_a_bag_that_identifies(tmp_path):
    require_scripts('bag_recorder', 'trajectory_generator', 'joint_sim', 'pam_identify')
    bag = tmp_path / 'prbs_bag'
    with ProcessHarness(tmp_path) as harness:
        processes = start_launched(harness, LaunchFile(IDENTIFICATION, SHARES),
                                   tmp_path / 'launch', bag=str(bag), duration='4.0')
        simulator = processes['joint_sim']
        simulator.popen.wait(timeout=START_TIMEOUT)
        assert simulator.popen.returncode == 0, harness.outputs()
        # on_exit="shutdown": launch then sends SIGINT to every process still running.
        for name, process in processes.items():
            if name != 'joint_sim':
                assert process.stop(signal.SIGINT) == 0, harness.outputs()
        assert_no_ignored_parameter(harness)
    messages = read_bag(bag)
    stamps = [stamp_seconds(m) for _, m in messages['/joint_states']]
    # Lockstep: every sample from t = 0 to the duration, none missing.
    assert stamps[0] == 0.0 and stamps[-1] == pytest.approx(4.0)
    assert len(stamps) == 401 and len(messages['/valve_command']) >= 400
    commands = {m.data for _, m in messages['/valve_command']}
    assert commands == {4.8, 5.2}, 'the PRBS of 5 +- 0.2 V'
    model = tmp_path / 'model.yaml'
    identified = subprocess.run(
        [str(script_path('pam_identify')), str(bag), '--method', 'ls', '--integrator',
         '--na', '3', '--nb', '3', '--out', str(model)],
        capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL)
    assert identified.returncode == 0, identified.stderr
    assert 'model' in yaml.safe_load(model.read_text())['/**']['ros__parameters']


@pytest.mark.ros
def test_loop_launch_tracks_the_ladder(tmp_path):
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    require_scripts(*LOOP_SCRIPTS)
    with ProcessHarness(tmp_path) as harness, Observer(harness.domain_id) as observer:
        observer.subscribe('joint_states', JointState)
        observer.subscribe('controller_diagnostics', Float64MultiArray)
        loop = Loop(harness, observer, model_file=None, processes={})
        loop.processes = start_launched(harness, LaunchFile(LOOP, SHARES), tmp_path / 'launch')
        wait_controlling(loop, since=0.0)
        controlling_since = loop.sim_time()
        # The first of the ladder's steps the controller was in time for (a process start
        # takes 1 s alone, more on a loaded machine; realtime, the steps do not wait).
        upcoming = [i for i, t in enumerate(LADDER_STEPS) if t > controlling_since + 0.5]
        assert upcoming, f'the controller took over only at {controlling_since:.1f} s'
        step = upcoming[0]
        end = LADDER_STEPS[step + 1] if step + 1 < len(LADDER_STEPS) else LADDER_STEPS[step] + 3
        loop.wait_sim_time(end, timeout=end - controlling_since + 30.0)
        error = settled_error(loop, LADDER_STEPS, step, end)
        print(f'controlling from {controlling_since:.2f} s; step {step} at '
              f'{LADDER_STEPS[step]} s: settled |e| {math.degrees(error):.3f} deg')
        judge_tracking(loop.missed_fraction(), {f'step at {LADDER_STEPS[step]} s': error})
        assert all(p.alive() for p in loop.processes.values()), harness.outputs()
        assert_no_ignored_parameter(harness)
