"""Thin rclpy nodes: parse parameters, call the layers above, publish.

:data:`PIPELINE` is the node suite's pipeline, the executables ``motorace run``, ``motorace
rehearse`` and the live replay start (importing this package imports no ROS module).
"""

__all__ = ['PIPELINE']

PIPELINE = ('telemetry', 'battery_estimator', 'lap_predictor', 'deployment_planner')
"""The pipeline's executables, in start order."""
