"""Thin rclpy nodes: parse parameters, call the layers above, publish.

:data:`PIPELINE` is the node suite's pipeline, the executables ``motorace run``, ``motorace
rehearse`` and the live replay start (importing this package imports no ROS module).

Importing it also sets the DDS transport of this process and of the processes it starts
(:data:`DDS_TRANSPORT_ENV`), unless the environment already chooses one: UDP on the
loopback, not Fast DDS's default shared memory. A process killed outright (``kill -9``,
a crash, the OOM killer) leaves its shared-memory port locked, and the next participant
that opens that port blocks for ever in its creation (eProsima/Fast-DDS#1144, #6117):
on this machine 6 of 20 ``rehearse`` runs interrupted after others were killed hung in
``Node.__init__`` under load, and a node ``motorace run`` restarts after a crash could too.
Set ``FASTDDS_BUILTIN_TRANSPORTS=DEFAULT`` to have shared memory back.
"""

import os

__all__ = ['DDS_TRANSPORT_ENV', 'PIPELINE']

PIPELINE = ('telemetry', 'battery_estimator', 'lap_predictor', 'deployment_planner')
"""The pipeline's executables, in start order."""

DDS_TRANSPORT_ENV = ('FASTDDS_BUILTIN_TRANSPORTS', 'UDPv4')
"""The environment variable (Fast DDS ≥ 2.13) and value motorace sets when it is unset."""

os.environ.setdefault(*DDS_TRANSPORT_ENV)
