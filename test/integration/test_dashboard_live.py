"""The pit-wall page in headless Chromium over real DDS: values follow the topics; stale shows.

The dashboard node runs as its own process; this test publishes the contract topics with
rclpy (:class:`motorace.nodes.dashboard_feed.ContractFeed`) and reads the page's DOM through the
Chrome DevTools Protocol (aiohttp WebSocket client). The screenshot is saved to
``build/test-artifacts/dashboard.png``.
"""

import asyncio
import base64
import itertools
import json
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import aiohttp
import pytest
from ros_helpers import ros_node, spin_until

from motorace.dashboard.messages import TOPICS
from motorace.nodes.dashboard_feed import ContractFeed, frame

BIN = Path(sys.executable).parent
ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = ROOT / 'build' / 'test-artifacts'
CHROMIUM = shutil.which('chromium') or '/usr/bin/chromium'
CHROMIUM_FLAGS = [
    '--headless',
    '--no-sandbox',
    '--disable-gpu',
    '--disable-quic',
    '--no-first-run',
    '--disable-background-networking',
    '--disable-component-update',
    '--disable-sync',
    '--window-size=1300,1100',
]


def start_dashboard(*params):
    """Start the dashboard executable on a free port; return (process, url)."""
    args = [str(BIN / 'dashboard'), '--ros-args', '-p', 'port:=0', *params]
    proc = subprocess.Popen(args, stderr=subprocess.PIPE, text=True)
    end = time.monotonic() + 30
    while time.monotonic() < end:
        line = proc.stderr.readline()
        if m := re.search(r'pit wall at (http://\S+/)', line):
            return proc, m[1]
        if proc.poll() is not None:
            break
    proc.kill()
    raise AssertionError(f'dashboard did not start: {proc.stderr.read()}')


def stop(proc):
    proc.terminate()
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()


class Page:
    """A minimal CDP client: evaluate JavaScript and take screenshots."""

    def __init__(self, ws):
        self.ws = ws
        self.ids = itertools.count(1)

    async def call(self, method, **params):
        i = next(self.ids)
        await self.ws.send_str(json.dumps({'id': i, 'method': method, 'params': params}))
        while True:
            msg = json.loads((await self.ws.receive()).data)
            if msg.get('id') == i:
                assert 'error' not in msg, msg
                return msg['result']

    async def value(self, expression):
        result = await self.call('Runtime.evaluate', expression=expression, returnByValue=True)
        return result['result'].get('value')


async def open_page(session, profile, url):
    proc = subprocess.Popen(
        [
            CHROMIUM,
            *CHROMIUM_FLAGS,
            f'--user-data-dir={profile}',
            '--remote-debugging-port=0',
            url,
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        return proc, await _connect(session, profile / 'DevToolsActivePort', url)
    except BaseException:  # a browser that never came up is not left running
        proc.kill()
        proc.wait(10)
        raise


async def _connect(session, port_file, url):
    for _ in range(300):
        if port_file.exists() and port_file.read_text().strip():
            break
        await asyncio.sleep(0.05)
    port = port_file.read_text().split()[0]
    pages = []
    for _ in range(100):
        targets = await (await session.get(f'http://127.0.0.1:{port}/json/list')).json()
        pages = [t for t in targets if t['type'] == 'page' and t['url'].startswith(url)]
        if pages:
            break
        await asyncio.sleep(0.1)
    assert pages, f'chromium opened no page of {url}'
    ws = await session.ws_connect(pages[0]['webSocketDebuggerUrl'], max_msg_size=0)
    return Page(ws)


DOM = """JSON.stringify({
  limit: document.getElementById('torque-limit').dataset.value,
  limitText: document.getElementById('torque-limit').textContent,
  soc: document.getElementById('soc').textContent,
  socValue: document.getElementById('soc').dataset.value,
  lapTime: document.getElementById('lap-time').textContent,
  limits: document.querySelectorAll('#limits tbody tr').length,
  plannerStale: document.querySelector('[data-panel=planner]').classList.contains('stale'),
  connection: document.getElementById('connection').textContent,
})"""


@pytest.mark.slow  # ~10 s: four publish/read rounds and 2 s of silence
@pytest.mark.skipif(
    not Path(CHROMIUM).exists(), reason='chromium missing: scripts/install-chromium'
)
def test_page_follows_the_topics_and_shows_stale(tmp_path):
    dashboard, url = start_dashboard('-p', 'track:=assen')
    seen = []
    try:
        with ros_node('dashboard_feed') as (node, executor):
            feed = ContractFeed(node)
            assert spin_until(executor, feed.matched, 20), 'dashboard never subscribed'

            async def scenario():
                async with aiohttp.ClientSession() as session:
                    chrome, page = await open_page(session, tmp_path / 'profile', url)
                    try:
                        for k in (0, 13, 27, 41):
                            want = frame(k)['torque_limit']
                            end = time.monotonic() + 30.0  # a loaded machine: as long as needed
                            while True:  # repeats: discovery may drop the first
                                feed.publish(k)
                                spin_until(executor, lambda: False, 0.1)
                                await asyncio.sleep(0.5)
                                dom = json.loads(await page.value(DOM) or '{}')
                                shown = dom.get('limit') or 'nan'
                                if float(shown) == want or time.monotonic() > end:
                                    break
                            seen.append((k, dom))
                        shot = await page.call('Page.captureScreenshot', format='png')
                        ARTIFACTS.mkdir(parents=True, exist_ok=True)
                        (ARTIFACTS / 'dashboard.png').write_bytes(base64.b64decode(shot['data']))
                        await asyncio.sleep(2.0)  # nothing published: the panels go stale
                        seen.append(('silent', json.loads(await page.value(DOM))))
                    finally:
                        chrome.terminate()
                        chrome.wait(10)

            asyncio.run(scenario())
    finally:
        stop(dashboard)
    for k, dom in seen[:-1]:
        f = frame(k)
        assert dom['connection'] == 'live'
        assert float(dom['limit']) == f['torque_limit'], (k, dom)
        assert dom['limitText'] == f'{f["torque_limit"]:.1f}'
        assert float(dom['socValue']) == pytest.approx(f['soc'] * 100, abs=1e-4)  # float32
        assert float(dom['soc']) == pytest.approx(f['soc'] * 100, abs=0.051)
        assert dom['lapTime'] == f'{f["prediction"][0]:.2f}'
        assert dom['limits'] == 4
        assert not dom['plannerStale']
    assert len({dom['limit'] for _, dom in seen[:-1]}) == 4  # the values changed
    assert len({dom['soc'] for _, dom in seen[:-1]}) == 4
    silent = seen[-1][1]
    assert silent['plannerStale']
    assert silent['limitText'] == 'STALE'
    assert silent['soc'] == 'STALE'
    assert (ARTIFACTS / 'dashboard.png').stat().st_size > 10_000


def _feed(*groups):
    feed = [sys.executable, '-m', 'motorace.nodes.dashboard_feed']
    cmd = [*feed, '--groups', *groups, '--rate', '10']
    return subprocess.Popen(cmd, stderr=subprocess.DEVNULL)


async def _until(ws, done, timeout):
    """Read snapshots until ``done(snapshot)``; return (seconds waited, snapshot)."""
    start = time.monotonic()
    while time.monotonic() - start < timeout:
        msg = json.loads((await ws.receive(timeout=timeout)).data)
        if msg.get('type') == 'snapshot' and done(msg):
            return time.monotonic() - start, msg
    raise AssertionError(f'condition not met within {timeout} s')


def test_killed_planner_turns_stale_within_2_s_and_recovers():
    dashboard, url = start_dashboard()
    planner = _feed('planner')
    fresh = lambda s: not s['panels']['planner']['stale']  # noqa: E731
    try:

        async def scenario():
            async with aiohttp.ClientSession() as session:
                ws = await session.ws_connect(url + 'ws')
                await _until(ws, fresh, 20)
                planner.kill()
                planner.wait(10)
                went_stale, snap = await _until(ws, lambda s: not fresh(s), 5)
                assert snap['panels']['planner']['age_s'] > 1.5
                restarted = _feed('planner')
                try:
                    recovered, snap = await _until(ws, fresh, 20)
                finally:
                    restarted.terminate()
                    restarted.wait(10)
                return went_stale, recovered, snap

        went_stale, recovered, snap = asyncio.run(scenario())
    finally:
        planner.kill()
        stop(dashboard)
    print(f'planner stale after {went_stale:.2f} s; recovered {recovered:.2f} s after restart')
    assert went_stale < 2.0
    assert snap['panels']['planner']['torque_limit_nm'] is not None
    assert len(snap['panels']['planner']['limits']) == 4
    assert recovered < 10.0


@pytest.mark.parametrize(
    ('param', 'needle'),
    [('update_rate_hz:=0.0', 'update_rate_hz'), ('track:=atlantis', 'atlantis')],
)
def test_bad_parameter_exits_2_with_one_line(param, needle):
    done = subprocess.run(
        [str(BIN / 'dashboard'), '--ros-args', '-p', 'port:=0', '-p', param],
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
    )
    assert done.returncode == 2
    assert needle in done.stderr
    assert 'Traceback' not in done.stderr


def test_foxglove_streams_the_topics_as_cdr(tmp_path):
    from motorace.io.bags import typestore

    dashboard, _ = start_dashboard('-p', 'foxglove:=true', '-p', 'foxglove_port:=0')
    try:
        port = re.search(r'foxglove at ws://\S+:(\d+)', dashboard.stderr.readline())[1]
        with ros_node('dashboard_feed') as (node, executor):
            feed = ContractFeed(node)
            assert spin_until(executor, feed.matched, 20)

            async def scenario():
                async with aiohttp.ClientSession() as session:
                    ws = await session.ws_connect(
                        f'ws://127.0.0.1:{port}/', protocols=('foxglove.sdk.v1',)
                    )
                    channels = {}
                    while '/strategy/torque_limit' not in channels:
                        msg = json.loads((await ws.receive(timeout=10)).data)
                        if msg['op'] == 'advertise':
                            channels.update({c['topic']: c for c in msg['channels']})
                    chan = channels['/strategy/torque_limit']
                    sub = {'id': 7, 'channelId': chan['id']}
                    await ws.send_str(json.dumps({'op': 'subscribe', 'subscriptions': [sub]}))
                    await asyncio.sleep(0.5)
                    for _ in range(3):
                        feed.publish(5)
                        await asyncio.sleep(0.1)
                    while True:
                        msg = await ws.receive(timeout=10)
                        if msg.type == aiohttp.WSMsgType.BINARY and msg.data[0] == 1:
                            return channels, chan, msg.data

            channels, chan, data = asyncio.run(scenario())
    finally:
        stop(dashboard)
    assert set(channels) == set(TOPICS)
    assert (chan['encoding'], chan['schemaEncoding']) == ('cdr', 'ros2msg')
    assert int.from_bytes(data[1:5], 'little') == 7
    value = typestore().deserialize_cdr(bytes(data[13:]), 'std_msgs/msg/Float64').data
    assert value == frame(5)['torque_limit']


def _write_session(path, n):
    from motorace.io.bags import battery_msg, float64_msg, labelled_array_msg, write_bag
    from motorace.nodes.dashboard_feed import PREDICTION, STRAIGHTS

    items = []
    for k in range(n):
        f, t = frame(k), 10**18 + k * 10**8
        items += [
            ('/strategy/torque_limits', labelled_array_msg(STRAIGHTS, f['torque_limits']), t),
            ('/strategy/torque_limit', float64_msg(f['torque_limit']), t),
            (
                '/battery/state',
                battery_msg(
                    t,
                    voltage_v=f['voltage_v'],
                    current_a=-200.0,
                    percentage=f['soc'],
                    temperature_c=30.0,
                ),
                t,
            ),
            ('/lap/progress', labelled_array_msg(['lap', 'distance_m'], [0, f['distance_m']]), t),
            ('/lap/prediction', labelled_array_msg(PREDICTION, f['prediction']), t),
        ]
    write_bag(path, items)


@pytest.mark.skipif(
    not Path(CHROMIUM).exists(), reason='chromium missing: scripts/install-chromium'
)
def test_finished_session_from_a_bag_renders_in_the_same_page(tmp_path):
    bag, n = tmp_path / 'derived.mcap', 120
    _write_session(bag, n)
    cmd = [
        str(BIN / 'motorace'),
        '--json',
        'dashboard',
        '--bag',
        str(bag),
        '--port',
        '0',
        '--track',
        'assen',
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        url = re.search(r' at (http://\S+/)', proc.stdout.readline())[1]

        async def scenario():
            async with aiohttp.ClientSession() as session:
                chrome, page = await open_page(session, tmp_path / 'profile', url)
                try:
                    end = time.monotonic() + 60.0  # a loaded machine: the page's first data
                    while True:
                        await asyncio.sleep(0.5)
                        dom = json.loads(await page.value(DOM) or '{}')  # {}: not loaded yet
                        shown = dom.get('connection', 'connecting…')
                        if shown != 'connecting…' or time.monotonic() > end:
                            break
                    await asyncio.sleep(1.0)  # connected: the session's data, as before
                    dom = json.loads(await page.value(DOM))
                    history = await page.value('history.soc.filter((v) => v !== null).length')
                    shot = await page.call('Page.captureScreenshot', format='png')
                    ARTIFACTS.mkdir(parents=True, exist_ok=True)
                    (ARTIFACTS / 'dashboard-bag.png').write_bytes(base64.b64decode(shot['data']))
                    return dom, history
                finally:
                    chrome.terminate()
                    chrome.wait(10)

        dom, history = asyncio.run(scenario())
    finally:
        proc.send_signal(subprocess.signal.SIGINT)
        try:
            out, err = proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:  # never leave the server behind
            proc.kill()
            out, err = proc.communicate()
            raise
    last = frame(n - 1)
    assert dom['connection'] == 'session (bag)'
    assert float(dom['limit']) == last['torque_limit']
    assert float(dom['socValue']) == pytest.approx(last['soc'] * 100, abs=1e-4)
    assert dom['lapTime'] == f'{last["prediction"][0]:.2f}'
    assert dom['limits'] == 4
    assert history >= (n / 10) / 0.5 - 1  # the whole session's SOC history, 0.5 s steps
    assert proc.returncode == 0, err
    assert json.loads(out.strip().splitlines()[-1])['messages'] == 5 * n
