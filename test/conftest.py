"""Shared pytest fixtures: every test session runs ROS 2 on loopback in a domain of its own."""

from __future__ import annotations

import os
import tempfile
from typing import Iterator

import pytest

# Set before anything imports rclpy: discovery on loopback only, a domain of this session's own,
# logs in a temporary folder (RUNTIME.md). scripts/test.sh sets them too; this covers a bare
# `pytest` run.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(10 + os.getpid() % 90))
os.environ.setdefault('ROS_LOG_DIR', tempfile.mkdtemp(prefix='pam_test_roslog_'))
os.environ.setdefault('MPLBACKEND', 'Agg')


@pytest.fixture
def ros_context() -> Iterator[object]:
    """Yield a fresh rclpy context for one test, shut down afterwards (nothing left spinning)."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    try:
        yield context
    finally:
        if context.ok():
            rclpy.shutdown(context=context)


class Spinner:
    """Nodes spun on a SingleThreadedExecutor in a thread; :meth:`stop` ends it cleanly."""

    def __init__(self, context, nodes) -> None:
        import threading

        from rclpy.executors import SingleThreadedExecutor

        self.nodes = nodes
        self.executor = SingleThreadedExecutor(context=context)
        for node in nodes:
            self.executor.add_node(node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()
        self.stopped = False

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException

        try:
            self.executor.spin()
        except ExternalShutdownException:
            pass

    def __enter__(self) -> 'Spinner':
        """Return the (already spinning) spinner, so it can be used in ``with``."""
        return self

    def __exit__(self, *exc: object) -> None:
        """Stop the spinner (see :meth:`stop`)."""
        self.stop()

    def stop(self) -> None:
        """Shut the executor down, join its thread, destroy the nodes (idempotent)."""
        if self.stopped:
            return
        self.stopped = True
        self.executor.shutdown(timeout_sec=5.0)
        self._thread.join(timeout=10.0)
        for node in self.nodes:
            node.destroy_node()


@pytest.fixture
def spin_nodes(ros_context) -> Iterator[object]:
    """
    Spin nodes in a thread; the fixture is a function of the nodes returning a Spinner.

    At teardown every spinner still running is stopped (executor shut down, thread joined,
    nodes destroyed) before ``ros_context`` shuts the context down.
    """
    started: list[Spinner] = []

    def start(*nodes) -> Spinner:
        spinner = Spinner(ros_context, nodes)
        started.append(spinner)
        return spinner

    try:
        yield start
    finally:
        for spinner in started:
            spinner.stop()


@pytest.fixture
def wait_until():
    """Poll a predicate until it holds or ``timeout`` s pass; return whether it held."""
    import time

    def wait(predicate, timeout: float = 10.0, poll: float = 0.005) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(poll)
        return bool(predicate())

    return wait


@pytest.fixture
def ros_subprocess_env(tmp_path) -> Iterator[dict]:
    """
    Give the environment for a console-script subprocess: loopback, this session's domain.

    It asks Fast DDS for its UDPv4 transport only; under ``ROS_AUTOMATIC_DISCOVERY_RANGE=
    LOCALHOST`` rmw_fastrtps sets the transports itself and shared memory is used all the same
    (measured: a killed subprocess leaves its segment). At teardown the harness's sweep removes
    every segment made during the test that no other live process holds (the one clean-up of
    every test; ``scripts/env.sh`` runs ``fastdds shm clean`` once at the end of a session).
    """
    import sys
    from pathlib import Path

    from process_harness import clean_shm, shm_segments

    before = shm_segments()
    bin_dir = str(Path(sys.executable).parent)
    env = dict(os.environ, PYTHONUNBUFFERED='1', ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               ROS_LOG_DIR=str(tmp_path / 'ros_log'), FASTDDS_BUILTIN_TRANSPORTS='UDPv4',
               PATH=bin_dir + os.pathsep + os.environ.get('PATH', ''))
    env.pop('ROS_LOCALHOST_ONLY', None)
    try:
        yield env
    finally:
        clean_shm(before)


@pytest.fixture
def isolated_ros(ros_subprocess_env) -> Iterator[object]:
    """
    Give a ROS domain of this test's own: an rclpy context in it and a subprocess env.

    For tests that pair in-process nodes with console-script subprocesses: a participant of an
    earlier test's subprocess, still within its discovery lease, cannot match here. Yields an
    object with ``context``, ``env``, ``domain_id`` and ``spin(*nodes) -> Spinner``.
    """
    from types import SimpleNamespace

    import rclpy
    from rclpy.context import Context

    from process_harness import allocate_domain_id, release_domain_id

    domain_id = allocate_domain_id()
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    spinners: list[Spinner] = []

    def spin(*nodes) -> Spinner:
        spinners.append(Spinner(context, nodes))
        return spinners[-1]

    try:
        yield SimpleNamespace(context=context, domain_id=domain_id, spin=spin,
                              env=dict(ros_subprocess_env, ROS_DOMAIN_ID=str(domain_id)))
    finally:
        for spinner in spinners:
            spinner.stop()
        if context.ok():
            rclpy.shutdown(context=context)
        release_domain_id(domain_id)
