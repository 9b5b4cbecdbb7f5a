"""Dashboard cost: CPU of the node at 10 Hz topics + 10 Hz pushes, push rate, snapshot time.

The dashboard runs as its own process (as in the pipeline); this process publishes every
contract topic at 10 Hz (:class:`motorace.nodes.dashboard_feed.ContractFeed`) and holds one
WebSocket client. CPU is the node's user+system time over the window, in % of one core.
"""

from __future__ import annotations

import asyncio
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

from bench import Figure, best_time

WINDOW_S = 10.0
WARMUP_S = 2.0


def _cpu_s(pid: int) -> float:
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _start_dashboard() -> tuple[subprocess.Popen, str]:
    exe = Path(sys.executable).parent / 'dashboard'
    args = [str(exe), '--ros-args', '-p', 'port:=0', '-p', 'track:=isle_of_man_tt']
    proc = subprocess.Popen(args, stderr=subprocess.PIPE, text=True)
    while (line := proc.stderr.readline()) or proc.poll() is None:
        if m := re.search(r'pit wall at (http://\S+/)', line):
            return proc, m[1]
    raise RuntimeError('dashboard did not start')


async def _measure(url: str, pid: int, feed, executor) -> tuple[float, float]:
    import aiohttp

    async with aiohttp.ClientSession() as session:
        ws = await session.ws_connect(url + 'ws')
        received = 0

        async def consume() -> None:
            nonlocal received
            async for msg in ws:
                if json.loads(msg.data).get('type') == 'snapshot':
                    received += 1

        reader = asyncio.create_task(consume())
        k, t0 = 0, time.monotonic()
        cpu0 = wall0 = None
        count0 = 0
        while time.monotonic() - t0 < WARMUP_S + WINDOW_S:
            feed.publish(k)
            executor.spin_once(timeout_sec=0)
            k += 1
            if cpu0 is None and time.monotonic() - t0 >= WARMUP_S:
                cpu0, wall0, count0 = _cpu_s(pid), time.monotonic(), received
            await asyncio.sleep(max(0.0, t0 + k / 10.0 - time.monotonic()))
        cpu = (_cpu_s(pid) - cpu0) / (time.monotonic() - wall0) * 100.0
        rate = (received - count0) / (time.monotonic() - wall0)
        reader.cancel()
        await ws.close()
    return cpu, rate


def _snapshot_time() -> float:
    from motorace.dashboard.session import build_state
    from motorace.io.bags import battery_msg, float64_msg, labelled_array_msg

    state = build_state(stale_after_s=1.5, history_s=1200.0, track='isle_of_man_tt')
    labels = [f'S{i}:{i * 1000}-{i * 1000 + 500}' for i in range(40)]
    state.update('/strategy/torque_limits', labelled_array_msg(labels, [300.0] * 40), 0.0)
    state.update('/strategy/torque_limit', float64_msg(300.0), 0.0)
    state.update('/battery/state', battery_msg(0, voltage_v=700, current_a=-1), 0.0)
    state.update('/lap/progress', labelled_array_msg(['lap', 'distance_m'], [0, 1234.5]), 0.0)
    return best_time(
        lambda: json.dumps(state.snapshot(0.5), separators=(',', ':')), repeat=5, number=200
    )


def run() -> list[Figure]:
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from motorace.nodes.dashboard_feed import ContractFeed

    proc, url = _start_dashboard()
    context = Context()
    rclpy.init(context=context)
    node = Node('bench_dashboard_feed', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        feed = ContractFeed(node)
        end = time.monotonic() + 20
        while not feed.matched() and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        cpu, rate = asyncio.run(_measure(url, proc.pid, feed, executor))
    finally:
        proc.terminate()
        proc.wait(10)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    return [
        Figure('dashboard node CPU (10 Hz topics, 1 client)', cpu, '% core', '< 5 %'),
        Figure('dashboard WebSocket push rate', rate, 'Hz', '>= 5 Hz'),
        Figure(
            'dashboard snapshot + JSON (40 straights)', _snapshot_time() * 1e6, 'us', '< 1000 us'
        ),
    ]
