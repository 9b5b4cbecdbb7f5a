"""Assemble a dashboard: state with its track map, the server, and finished sessions from bags.

Shared by the live node (:mod:`motorace.nodes.dashboard`) and ``motorace dashboard --bag``,
so the post-session debrief shows exactly the live view.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from motorace.dashboard.geometry import TrackMap, load_plan_straights, track_map
from motorace.dashboard.messages import TOPICS
from motorace.dashboard.server import DashboardServer, ServerConfig, make_app
from motorace.dashboard.state import DashboardConfig, DashboardState
from motorace.errors import BagError, ConfigError
from motorace.units import NS_PER_S

__all__ = ['BagSession', 'build_state', 'start_server']


def build_state(
    *, stale_after_s: float, history_s: float, track: str = '', plan_file: str = ''
) -> DashboardState:
    """A :class:`DashboardState` with the map of ``track`` and straights of ``plan_file``.

    Raises
    ------
    ConfigError
        For non-positive ``stale_after_s``/``history_s`` or an unreadable plan file.
    TrackError
        For an unknown track name or unreadable track file.
    """
    for key, value in (('stale_after_s', stale_after_s), ('history_s', history_s)):
        if not value > 0.0:
            raise ConfigError('dashboard', key, f'must be > 0, got {value}')
    tmap: TrackMap | None = None
    if track:
        from motorace.io.tracks import load_track

        tmap = track_map(load_track(track))
    straights = tuple(load_plan_straights(plan_file)) if plan_file else ()
    config = DashboardConfig(stale_after_s=stale_after_s, history_s=history_s, straights=straights)
    return DashboardState(config, tmap)


def start_server(
    state: DashboardState, clock: Callable[[], float], config: ServerConfig, mode: str = 'live'
) -> DashboardServer:
    """Serve ``state`` (snapshots at ``clock()``) and return the running server.

    ``mode`` is 'live' (times are the monotonic clock) or 'bag' (seconds into the session).

    Raises
    ------
    ConfigError
        For a bad rate, message limit or port, or when the address cannot be bound.
    """
    if not config.rate_hz > 0.0:
        raise ConfigError('dashboard', 'update_rate_hz', f'must be > 0, got {config.rate_hz}')
    if config.max_message_bytes < 64:
        raise ConfigError('dashboard', 'max_message_bytes', 'must be >= 64')
    if not 0 <= config.port <= 65535:
        raise ConfigError('dashboard', 'port', f'must be 0..65535, got {config.port}')
    info = {'mode': mode, 'track': None if state.track is None else state.track.as_json()}
    app = make_app(lambda: state.snapshot(clock()), state.history, info, config)
    return DashboardServer(app, config).start()


@dataclass
class BagSession:
    """A finished session read from a bag (e.g. ``derived.mcap`` of ``motorace replay``).

    ``rate=None`` feeds everything at once and shows the end of the session with its full
    history; a positive ``rate`` replays the session at that multiple of real time.
    Times on the page are seconds from the first message of the bag.
    """

    path: Path
    state: DashboardState
    rate: float | None = None

    def __post_init__(self) -> None:
        from motorace.io.bags import BagReader

        if self.rate is not None and not self.rate > 0.0:
            raise ConfigError('dashboard', 'rate', f'must be > 0, got {self.rate}')
        reader = BagReader(self.path)
        present = [t for t in TOPICS if reader.counts.get(t)]
        if not present:
            reader.close()
            raise BagError(
                f'{self.path}: none of the dashboard topics ({", ".join(TOPICS)}) in the bag'
            )
        self._reader = reader
        self._start_ns = reader.start_ns
        self.duration_s = (reader.end_ns - reader.start_ns) / NS_PER_S
        self.topics = present
        self.fed = 0
        self._wall0 = time.monotonic()
        self._done = threading.Event()
        if self.rate is None:
            self._feed()
        else:
            threading.Thread(target=self._feed, name='dashboard-bag', daemon=True).start()

    def wait(self, timeout: float | None = None) -> bool:
        """Wait until every message is fed; False on timeout."""
        return self._done.wait(timeout)

    def clock(self) -> float:
        """Bag time [s] shown now: the end when fed at once, else the replay position."""
        if self.rate is None or self._done.is_set():
            return self.duration_s
        return min(self.duration_s, (time.monotonic() - self._wall0) * self.rate)

    def _feed(self) -> None:
        try:
            for raw, msg in self._reader.messages(self.topics):
                t = (raw.log_time_ns - self._start_ns) / NS_PER_S
                if self.rate is not None:
                    delay = self._wall0 + t / self.rate - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                self.state.update(raw.topic, msg, t)
                self.fed += 1
        finally:
            self._done.set()
            self._reader.close()

    def summary(self) -> dict[str, Any]:
        """Bag, duration, topics and the messages fed and rejected."""
        return {
            'bag': str(self.path),
            'duration_s': round(self.duration_s, 3),
            'topics': self.topics,
            'messages': self.fed,
            'rejected': dict(self.state.rejected),
        }
