"""bag_player replays a real MCAP/sqlite3 bag over DDS with /clock in bag time."""

import subprocess
import sys
from pathlib import Path

import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_helpers import ros_node, spin_until
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu

BIN = Path(sys.executable).parent
T0 = 1_700_000_000_000_000_000
N_IMU = 100
# best effort as the player publishes sensors, with a queue deep enough for the whole burst
# (sensor-data depth 5 overflows when this test process spins slower than 200 Hz)
SENSOR_SUB = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)


def _write_bag(path: Path, storage: StoragePlugin) -> list[int]:
    ts = get_typestore(Stores.ROS2_JAZZY)
    ImuT = ts.types['sensor_msgs/msg/Imu']
    Header = ts.types['std_msgs/msg/Header']
    Stamp = ts.types['builtin_interfaces/msg/Time']
    Vec = ts.types['geometry_msgs/msg/Vector3']
    Quat = ts.types['geometry_msgs/msg/Quaternion']
    import numpy as np

    times = [T0 + i * 10_000_000 for i in range(N_IMU)]
    with Writer(path, version=9, storage_plugin=storage) as writer:
        conn = writer.add_connection('/imu/data_raw', ImuT.__msgtype__, typestore=ts)
        for i, t in enumerate(times):
            msg = ImuT(
                header=Header(stamp=Stamp(sec=t // 10**9, nanosec=t % 10**9), frame_id='imu_link'),
                orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0),
                orientation_covariance=np.full(9, -1.0),
                angular_velocity=Vec(x=float(i), y=0.0, z=0.0),
                angular_velocity_covariance=np.zeros(9),
                linear_acceleration=Vec(x=0.0, y=0.0, z=9.81),
                linear_acceleration_covariance=np.zeros(9),
            )
            writer.write(conn, t, ts.serialize_cdr(msg, ImuT.__msgtype__))
    return times


@pytest.mark.parametrize('storage', [StoragePlugin.MCAP, StoragePlugin.SQLITE3])
def test_replay_publishes_every_message_and_bag_time(tmp_path, storage):
    bag = tmp_path / 'bag'
    times = _write_bag(bag, storage)
    imu, clock = [], []
    with ros_node('bag_watch') as (node, executor):
        node.create_subscription(Imu, '/imu/data_raw', imu.append, SENSOR_SUB)
        node.create_subscription(Clock, '/clock', clock.append, 10)
        proc = subprocess.Popen(
            [
                str(BIN / 'bag_player'),
                '--ros-args',
                '-p',
                f'bag_path:={bag}',
                '-p',
                'rate:=2.0',
                '-p',
                'wait_for_subscribers_s:=10.0',
            ],
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            spin_until(executor, lambda: proc.poll() is not None and len(imu) >= N_IMU, 30)
            spin_until(executor, lambda: False, 0.3)
        finally:
            _, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert [m.angular_velocity.x for m in imu] == [float(i) for i in range(N_IMU)]
    stamps = [c.clock.sec * 10**9 + c.clock.nanosec for c in clock]
    assert set(stamps) <= set(times)
    assert stamps == sorted(stamps)
    # /clock is keep-last (depth 10): a slow reader on a loaded machine may miss a tick, never
    # the last one, and bag time runs forward to the last message
    assert len(stamps) >= 10
    assert stamps[-1] == max(times)


def test_bad_bag_path_exits_2_with_one_line(tmp_path):
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'not an mcap file at all')
    done = subprocess.run(
        [str(BIN / 'bag_player'), '--ros-args', '-p', f'bag_path:={junk}'],
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
    )
    assert done.returncode == 2
    assert str(junk) in done.stderr
    assert 'Traceback' not in done.stderr


def test_truncated_bag_plays_the_intact_part(tmp_path):
    from motorace.io.bags import BagReader

    bag = tmp_path / 'bag'
    _write_bag(bag, StoragePlugin.MCAP)
    storage = next(bag.glob('*.mcap'))
    data = storage.read_bytes()
    storage.write_bytes(data[: int(len(data) * 0.6)])
    intact = sum(1 for _ in BagReader(bag).raw_messages())
    assert 0 < intact < N_IMU
    imu = []
    with ros_node('bag_watch_damaged') as (node, executor):
        node.create_subscription(Imu, '/imu/data_raw', imu.append, SENSOR_SUB)
        proc = subprocess.Popen(
            [
                str(BIN / 'bag_player'),
                '--ros-args',
                '-p',
                f'bag_path:={bag}',
                '-p',
                'rate:=5.0',
                '-p',
                'wait_for_subscribers_s:=10.0',
            ],
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            spin_until(executor, lambda: proc.poll() is not None, 30)
            spin_until(executor, lambda: len(imu) >= intact, 2)
        finally:
            _, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert len(imu) == intact
    assert 'damaged' in err
