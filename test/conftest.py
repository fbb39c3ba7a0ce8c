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
    """A fresh rclpy context for one test, shut down afterwards (nothing left spinning)."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    try:
        yield context
    finally:
        if context.ok():
            rclpy.shutdown(context=context)
