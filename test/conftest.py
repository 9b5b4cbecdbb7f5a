"""Test-wide environment: DDS isolation and strict ROS message field checks.

Every test run gets its own ROS_DOMAIN_ID (from the pid; per worker under pytest-xdist)
and localhost-only discovery, so concurrent runs on one machine do not see each other's
traffic, and its own XDG_STATE_HOME (``motorace run`` persists the plan there), and
motorace's DDS transport (:data:`motorace.nodes.DDS_TRANSPORT_ENV`, set on import) for the
test's own participants.
Set before any rclpy import so subprocesses inherit them too.
"""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile

import motorace.nodes  # noqa: F401  (its DDS transport: before any participant)


def _domain_id() -> str:
    """100-219: from the pid, or per pytest-xdist worker from the controller's pid.

    Workers inherit the controller's environment (its conftest ran first), so each takes
    its own slot of the controller's block: two workers of one run never share a domain.
    """
    worker = os.environ.get('PYTEST_XDIST_WORKER')
    if worker is None:
        return os.environ.get('ROS_DOMAIN_ID') or str(100 + os.getpid() % 120)
    count = int(os.environ.get('PYTEST_XDIST_WORKER_COUNT', '1'))
    index = int(worker.removeprefix('gw'))
    blocks = max(120 // count, 1)
    return str(100 + (os.getppid() % blocks) * count + index % count)


os.environ['ROS_DOMAIN_ID'] = _domain_id()
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ['ROS_PYTHON_CHECK_FIELDS'] = '1'
os.environ.pop('ROS_LOCALHOST_ONLY', None)
os.environ['XDG_STATE_HOME'] = tempfile.mkdtemp(prefix='motorace-test-state-')
atexit.register(shutil.rmtree, os.environ['XDG_STATE_HOME'], True)
