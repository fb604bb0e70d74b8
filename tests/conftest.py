"""Shared test helpers.

* ``free_udp_ports(n)`` / the ``udp_ports`` fixture: n distinct free UDP ports on 127.0.0.1,
  found by binding port 0, so tests never use fixed defaults (14540, 14550, ...) and can run in
  parallel under pytest-xdist. The sockets are closed before returning; ports are handed out
  at most once per process and are spread per xdist worker to keep races unlikely.
* ``mission_dict`` fixture: a small valid mission as a dict (copy per test), to derive bad
  missions from.
* ``REPO`` / ``MISSIONS``: paths of the checkout and of ``missions/``.
"""

from __future__ import annotations

import copy
import os
import socket
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
MISSIONS = REPO / "missions"

_handed_out: set[int] = set()


def free_udp_ports(n: int = 1, consecutive: bool = False) -> list[int]:
    """Return ``n`` free UDP ports on 127.0.0.1 (consecutive if asked).

    Ports are discovered by binding port 0 (the kernel picks a free one). For a consecutive
    range the first port is discovered that way and the following ones are checked by binding.
    A port is never returned twice in one test process.
    """
    for _attempt in range(200):
        socks = []
        try:
            if consecutive:
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                s.bind(("127.0.0.1", 0))
                base = s.getsockname()[1]
                socks.append(s)
                if base + n > 65535:
                    continue
                ports = [base]
                for k in range(1, n):
                    t = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                    socks.append(t)
                    t.bind(("127.0.0.1", base + k))
                    ports.append(base + k)
            else:
                ports = []
                while len(ports) < n:
                    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                    s.bind(("127.0.0.1", 0))
                    socks.append(s)
                    ports.append(s.getsockname()[1])
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
        if len(set(ports)) == n and not (set(ports) & _handed_out):
            _handed_out.update(ports)
            return ports
    raise RuntimeError(f"could not find {n} free UDP ports")


@pytest.fixture
def udp_ports():
    """Callable fixture: ``udp_ports(n, consecutive=False) -> list[int]`` of free UDP ports."""
    return free_udp_ports


_MISSION = {
    "name": "tiny",
    "law": "consensus-digraph",
    "dim": 2,
    "duration": 1.0,
    "dt": 0.01,
    "seed": 3,
    "agents": {
        "count": 3,
        "mass": [1.0, 2.0, 3.0],
        "initial": {
            "position": [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]],
            "velocity": [[0.0, 0.0], [0.1, 0.0], [0.0, -0.1]],
        },
    },
    "graph": {"edges": [[1, 2], [2, 3], [3, 1]]},
    "gains": {"kappa1": 1.0, "kappa2": 2.0},
}


@pytest.fixture
def mission_dict():
    """A small valid consensus-digraph mission as a fresh dict."""
    return copy.deepcopy(_MISSION)


def worker_id() -> str:
    return os.environ.get("PYTEST_XDIST_WORKER", "gw0")
