"""motorace's processes use DDS over UDP unless told otherwise (motorace.nodes)."""

from __future__ import annotations

import os
import subprocess
import sys

from motorace.nodes import DDS_TRANSPORT_ENV

NAME, VALUE = DDS_TRANSPORT_ENV
PROBE = f'import os, motorace.nodes; print(os.environ.get({NAME!r}))'


def _probe(**env: str) -> str:
    base = {k: v for k, v in os.environ.items() if k != NAME}
    out = subprocess.run(
        [sys.executable, '-c', PROBE], env={**base, **env}, capture_output=True, text=True
    )
    return out.stdout.strip()


def test_importing_the_nodes_chooses_udp_when_nothing_is_set():
    assert VALUE == 'UDPv4'
    assert _probe() == 'UDPv4'


def test_a_transport_set_by_the_user_is_kept():
    assert _probe(**{NAME: 'DEFAULT'}) == 'DEFAULT'
