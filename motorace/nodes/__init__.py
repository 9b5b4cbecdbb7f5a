"""Thin rclpy nodes: parse parameters, call the layers above, publish.

:data:`PIPELINE` is the node suite's pipeline, the executables ``motorace run``, ``motorace
rehearse`` and the live replay start (importing this package imports no ROS module).

Importing it also sets the DDS transport of this process and of the processes it starts
(:data:`DDS_TRANSPORT_ENV`), unless the environment already chooses one: UDP, not Fast
DDS's default shared memory, whose ports a process killed outright leaves locked (see
:mod:`motorace.nodes.dds`). ``rmw_fastrtps`` still adds shared memory when discovery is
localhost-only (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, the tests); the commands that
start a pipeline clean its zombies first. ``FASTDDS_BUILTIN_TRANSPORTS=DEFAULT`` restores
Fast DDS's default.
"""

import os

__all__ = ['DDS_TRANSPORT_ENV', 'PIPELINE']

PIPELINE = ('telemetry', 'battery_estimator', 'lap_predictor', 'deployment_planner')
"""The pipeline's executables, in start order."""

DDS_TRANSPORT_ENV = ('FASTDDS_BUILTIN_TRANSPORTS', 'UDPv4')
"""The environment variable (Fast DDS ≥ 2.13) and value motorace sets when it is unset."""

os.environ.setdefault(*DDS_TRANSPORT_ENV)
