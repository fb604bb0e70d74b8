"""Fault injection from the Python API: loss, latency, a link outage, a silent and a dead vehicle.

Faults act on UDP datagrams (PX4 batches several messages per datagram, so a lost datagram
loses all of them) and on the simulated clock.
"""

import time

import pytest

from sitl_mock import MockConfig, MockFleet
from sitl_mock.testing import GroundStation


def _attitudes_between(gs, seconds):
    """ATTITUDE messages received during ``seconds`` of wall time, and their sim-time span (s)."""
    first = last = None
    count = 0
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        m = gs.recv("ATTITUDE", timeout=0.3)
        if m is None:
            continue
        count += 1
        first = m.time_boot_ms if first is None else first
        last = m.time_boot_ms
    span = 0.0 if first is None else (last - first) / 1000.0
    return count, span


@pytest.fixture(scope="module")
def fleet():
    cfg = MockConfig(estimator="ideal", n_quads=3, speed=1.0, seed=4).with_free_ports()
    with MockFleet(cfg) as f:
        yield f


def test_loss_drops_that_share_of_datagrams_only_on_that_vehicle(fleet):
    with GroundStation(fleet.api_port(0), target=1) as g0, GroundStation(fleet.api_port(1), target=2) as g1:
        assert g0.wait_heartbeat() is not None and g1.wait_heartbeat() is not None
        fleet.inject(vehicle=0, link="api", loss=0.5)
        c0, span0 = _attitudes_between(g0, 2.0)
        c1, span1 = _attitudes_between(g1, 1.0)
    fleet.inject(vehicle=0, link="api", loss=0.0)
    # ATTITUDE is 100 Hz on the API link: ~50 % of it arrives from vehicle 0, ~all from vehicle 1
    assert span0 > 1.0 and span1 > 0.5
    r0, r1 = c0 / (span0 * 100.0), c1 / (span1 * 100.0)
    assert 0.25 < r0 < 0.75, r0
    assert r1 > 0.75, r1
    assert fleet.counters()["api.tx_fault_dropped"] > 0


def test_latency_delays_replies(fleet):
    with GroundStation(fleet.api_port(2), target=3) as gs:
        assert gs.wait_heartbeat() is not None
        t0 = time.monotonic()
        assert gs.command(512, 148).result == 0
        fast = time.monotonic() - t0
        fleet.inject(vehicle=2, link="api", latency_ms=300)
        t0 = time.monotonic()
        ack = gs.command(512, 148, timeout=6.0, retries=1)
        slow = time.monotonic() - t0
        fleet.inject(vehicle=2, link="api", latency_ms=0)
    assert ack is not None and ack.result == 0
    assert slow >= 0.55 and slow > fast  # 300 ms each way (sim time at speed 1)


def test_link_outage_and_silent_vehicle(fleet):
    with GroundStation(fleet.api_port(1), target=2) as gs:
        assert gs.wait_heartbeat() is not None
        t = fleet.sim_time
        fleet.inject(vehicle=1, link="api", down_from=t + 0.2, down_for=1.0)
        fleet.wait_sim_time(t + 1.5)
        # nothing stamped inside the outage arrived; telemetry after it does
        lo, hi = int((t + 0.25) * 1000), int((t + 1.15) * 1000)
        assert gs.recv("ATTITUDE", timeout=1.0, cond=lambda m: lo <= m.time_boot_ms <= hi) is None
        gs.drain()
        assert gs.recv("ATTITUDE", timeout=2.0, cond=lambda m: m.time_boot_ms > hi) is not None
        # a vehicle that stops answering at a given time, for a while
        t = fleet.sim_time
        fleet.inject(vehicle=1, silent_from=t + 0.2, silent_for=1.5)
        fleet.wait_sim_time(t + 0.5)
        gs.drain()
        assert gs.command(512, 148, timeout=0.6, retries=2) is None  # no answer while silent
        fleet.wait_sim_time(t + 1.8)
        assert gs.command(512, 148) is not None


def test_dead_vehicle_goes_quiet_for_good_and_others_fly_on():
    cfg = MockConfig(estimator="ideal", n_quads=2, speed=2.0).with_free_ports()
    with MockFleet(cfg) as f, GroundStation(f.api_port(0), target=1) as g0, \
            GroundStation(f.api_port(1), target=2) as g1:
        for gs in (g0, g1):
            assert gs.command(400, 1).result == 0
            assert gs.command(22).result == 0
        f.wait_sim_time(f.sim_time + 3.0)
        assert not f.truth(0)["landed"]
        t_dead = f.sim_time + 0.1
        f.inject(vehicle=0, dies_at=t_dead)
        f.wait_sim_time(t_dead + 2.0)
        g0.drain()
        assert g0.recv(timeout=1.5) is None  # nothing at all from the dead vehicle
        tr = f.truth(0)
        assert tr["dead"] and not tr["armed"] and tr["landed"]  # motors off: it fell
        assert g1.recv("HEARTBEAT", timeout=3) is not None and not f.truth(1)["landed"]
