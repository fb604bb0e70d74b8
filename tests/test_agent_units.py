"""Decentralised flight, the parts: one row of the law, Definition 3.2 for one row, the
broadcast's encoding, the neighbour timeout, the radio model, refusals and bad input."""

from __future__ import annotations

import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from fleetctl.agent.neighbours import NeighbourTable, RowHysteresis
from fleetctl.agent.rowlaw import RowLaw, refuse_reason
from fleetctl.agent.swarm import Heard, SwarmLink, parse_agent_id, agent_id
from fleetctl.graph.hysteresis import hysteresis_reference
from fleetctl.link.frames import GeoPoint
from fleetctl.mission import load_mission
from fleetctl.mission.sampling import initial_state
from fleetctl.runtime.law import flight_controller
from fleetctl.state import FleetState
from sitl_mock.radio import RadioConfig, SwarmRadio

MISSIONS = ["missions/quickstart.yaml", "missions/leader_flock_5.yaml", "missions/ex3_7_proximity_accel_leader.yaml",
            "missions/ex3_4_digraph_accel_leader.yaml", "missions/ex4_3_flocking_obstacles.yaml"]
REF = GeoPoint(47.397742, 8.545594, 488.0)


@pytest.mark.parametrize("path", MISSIONS)
def test_row_law_is_the_fleet_law_row(path):
    """Each agent's row from its own state and its in-neighbours' equals the fleet law's row."""
    m = load_mission(path)
    ctrl = flight_controller(m)
    rng = np.random.default_rng(3)
    N, dim = m.n_agents, int(m.model.dim)
    st, _ = initial_state(m, rng)
    p = np.asarray(st.p) + rng.normal(0, 0.3, (N, dim))
    v, a = rng.normal(0, 0.3, (N, dim)), rng.normal(0, 0.2, (N, dim))
    S = FleetState(1.5, p, v, a)
    topo = ctrl.init_topology(S)
    u = ctrl.inputs(S, topo, ctrl.leader(1.5))
    nb = topo.neighbours
    for i in range(N):
        members = {int(s) for s, d in zip(nb.src, nb.dst) if d == i}
        heard = {j: Heard(j + 1, j + 1, 0.0, p[j], v[j], a[j]) for j in range(N) if j != i}
        # agents outside the neighbour set may hold anything: they are not used
        heard.update({j: Heard(j + 1, j + 1, 0.0, p[j] + 100.0, -v[j], None) for j in heard if j not in members})
        ui, _, _, _ = RowLaw(m, i, ctrl).inputs(1.5, p[i], v[i], a[i], heard, members)
        np.testing.assert_allclose(ui, u[i], atol=1e-12)


def test_row_hysteresis_is_definition_3_2():
    rng = np.random.default_rng(0)
    N, r, eps = 6, 5.0, 1.5
    p = rng.uniform(0, 8, (N, 2))
    rows = [RowHysteresis(i, r, eps) for i in range(N)]
    for i, h in enumerate(rows):
        h.start(p[i], {j: p[j] for j in range(N) if j != i})
    prev = hysteresis_reference(None, p, r, eps)
    for _ in range(60):
        p = p + rng.normal(0, 0.4, (N, 2))
        prev = hysteresis_reference(prev, p, r, eps)
        for i, h in enumerate(rows):
            members, _, _ = h.update(p[i], {j: p[j] for j in range(N) if j != i})
            assert members == {s for s, d in prev if d == i}


def test_unheard_neighbour_leaves_and_rejoins_only_by_the_addition_rule():
    h = RowHysteresis(0, 5.0, 1.0)
    h.start(np.zeros(2), {1: np.array([4.5, 0.0])})
    assert h.members == {1}
    assert h.update(np.zeros(2), {})[0] == set()                      # not heard: gone
    assert h.update(np.zeros(2), {1: np.array([4.5, 0.0])})[0] == set()  # 4.5 >= r - eps
    assert h.update(np.zeros(2), {1: np.array([3.9, 0.0])})[0] == {1}


def test_neighbour_table_holds_newest_and_times_out():
    t = NeighbourTable(3, 0, timeout_s=0.5)
    z = np.zeros(2)
    t.update([Heard(2, 2, 10.0, z + 1, z, None), Heard(2, 2, 9.0, z + 5, z, None), Heard(1, 1, 10.0, z, z, None)])
    assert set(t.current()) == {1}                      # own broadcast ignored
    assert t.current()[1].stamp == 10.0 and t.current()[1].p[0] == 1.0  # a late copy never wins
    assert t.expire(10.4) == [] and t.expire(10.6) == [1] and t.current() == {}


def _udp_pair():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s, s.getsockname()[1]


def test_broadcast_round_trip_utm_and_acceleration():
    sock, port = _udp_pair()
    tx = SwarmLink(f"udp://127.0.0.1:{port}", agent=3, sysid=7, ref=REF, send_acc=True).open()
    stamp = time.time()
    tx.broadcast(stamp, np.array([12.34, -5.67, 5.0]), np.array([0.5, -0.25, 0.1]), np.array([0.3, 0.2, 0.0]))
    rx = SwarmLink(f"udp://127.0.0.1:{port}", agent=1, sysid=1, ref=REF).open()
    for _ in range(2):
        data, _ = sock.recvfrom(4096)
        sock.sendto(data, rx.sock.getsockname())
    time.sleep(0.1)
    got = rx.poll()
    got = rx.poll() if not got else got
    assert len(got) == 1
    h = got[0]
    assert h.agent == 3 and h.sysid == 7 and abs(h.stamp - stamp) < 1e-5
    np.testing.assert_allclose(h.p, [12.34, -5.67, 5.0], atol=0.02)  # 1e-7 deg, mm
    np.testing.assert_allclose(h.v, [0.5, -0.25, 0.1], atol=0.006)   # cm/s
    # the acceleration comes in its own message right after: the next state carries it
    assert 7 in rx.acc_of
    np.testing.assert_allclose(rx.acc_of[7][1], [0.3, 0.2, 0.0], atol=1e-6)
    assert parse_agent_id(agent_id(12)) == 12 and parse_agent_id(b"other") is None
    tx.close(), rx.close(), sock.close()


def test_radio_range_loss_latency_and_cut():
    pos = np.array([[0.0, 0, 0], [5.0, 0, 0], [20.0, 0, 0]])
    base = 47000 + int(time.time() * 1000) % 5000
    cfg = RadioConfig(n=3, base_port=base, range_m=10.0, latency_ms=80.0, jitter_ms=10.0, seed=1)
    t = {"now": 0.0}
    radio = SwarmRadio(cfg, lambda: pos, clock=lambda: t["now"]).start()
    socks = []
    try:
        for i in range(3):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            s.settimeout(0.5)
            s.sendto(b"hello", ("127.0.0.1", cfg.port(i)))  # the radio learns where each modem's peer is
            socks.append(s)
        time.sleep(0.2)
        for s in socks:  # drain the registrations' copies
            s.settimeout(0.05)
            try:
                while True:
                    s.recvfrom(100)
            except socket.timeout:
                pass
        t0 = time.monotonic()
        socks[0].sendto(b"\xfe\x00state-of-0", ("127.0.0.1", cfg.port(0)))
        socks[1].settimeout(1.0)
        data, _ = socks[1].recvfrom(100)
        dt = time.monotonic() - t0
        assert data == b"\xfe\x00state-of-0" and 0.065 <= dt < 0.5  # 80 ± 10 ms (+ scheduling)
        socks[2].settimeout(0.3)
        with pytest.raises(socket.timeout):  # 20 m away: out of range
            socks[2].recvfrom(100)
        radio.inject(1, down_from=0.0)       # vehicle 1's radio cut from now on
        socks[0].sendto(b"again", ("127.0.0.1", cfg.port(0)))
        socks[1].settimeout(0.3)
        with pytest.raises(socket.timeout):
            socks[1].recvfrom(100)
        assert radio.counters["out_of_range"] >= 1 and radio.counters["cut"] >= 1
    finally:
        radio.stop()
        for s in socks:
            s.close()


def test_radio_never_waits_on_the_mocks_physics():
    """The bundled mock's radio reads the vehicles' true positions (its range test) from a copy
    the loop publishes, never under the loop's lock: a loop behind real time on a loaded machine
    re-takes that lock at once after every step, and a radio blocked on it forwarded nothing and
    sent no RADIO_STATUS, so every agent found its radio silent at once (two CI runs, 24 Dec).
    Here the loop is held on its lock for 2.5 s: the radio forwards and reports meanwhile."""
    import threading

    from fleetctl.agent.launch import free_udp_range
    from pymavlink.dialects.v20 import common as mavlink
    from sitl_mock import MockConfig, MockFleet

    cfg = MockConfig(n_quads=2, speed=1.0, seed=3, spawn_enu=[(0, 0, 0), (4, 0, 0)]).with_free_ports()
    with MockFleet(cfg) as fleet:
        radio = SwarmRadio(RadioConfig(n=2, base_port=free_udp_range(2), range_m=50.0, sysids=[1, 2]),
                           fleet.true_positions, clock=lambda: fleet.sim_time).start()
        socks = []
        try:
            for i in range(2):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                s.bind(("127.0.0.1", 0))
                s.sendto(b"hello", ("127.0.0.1", radio.cfg.port(i)))
                socks.append(s)
            # the published truth is the physics' and follows it
            assert fleet.wait_sim_time(0.5)
            first = fleet.true_positions()
            assert fleet.wait_sim_time(fleet.sim_time + 0.2)
            with fleet._lock:
                np.testing.assert_allclose(fleet.true_positions(), fleet.world_pos(), atol=1e-6)
            assert fleet.true_positions() is not first
            with fleet._lock:   # the loop stalls on its lock
                t_sim = fleet.sim_time
                t0 = time.monotonic()
                socks[0].sendto(b"\xfe\x00state-of-0", ("127.0.0.1", radio.cfg.port(0)))
                socks[1].settimeout(0.1)
                got, status = [], 0
                parser = mavlink.MAVLink(None)
                parser.robust_parsing = True
                while time.monotonic() - t0 < 2.5:
                    try:
                        data, _ = socks[1].recvfrom(1000)
                    except socket.timeout:
                        continue
                    if data.startswith(b"\xfe\x00"):
                        got.append(time.monotonic() - t0)
                    else:
                        status += sum(m.get_msgId() == 109 for m in parser.parse_buffer(data) or [])
                assert fleet.sim_time == t_sim   # the physics did stand still
            assert got and got[0] < 0.5, got
            assert status >= 2, status        # RADIO_STATUS once a second went on
        finally:
            radio.stop()
            for s in socks:
                s.close()


def test_radio_loss_rate():
    pos = np.zeros((2, 3))
    base = 42000 + int(time.time() * 1000) % 5000
    radio = SwarmRadio(RadioConfig(n=2, base_port=base, loss=0.3, seed=2), lambda: pos)
    for _ in range(4000):
        radio._broadcast(0, b"x")  # the routing decision alone (no peer: nothing sent)
    assert 0.26 < radio.counters["lost"] / 4000 < 0.34


def test_directed_flocking_is_refused_with_one_line():
    m = load_mission("missions/directed_flock_12.yaml")
    assert "γ" in refuse_reason(m)
    r = subprocess.run([sys.executable, "-m", "fleetctl", "agent", "missions/directed_flock_12.yaml", "--vehicle", "1",
                        "--connect", "udpin://127.0.0.1:1", "--swarm", "udp://127.0.0.1:2", "--start-at", "+5"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    lines = [l for l in r.stderr.splitlines() if l.strip()]
    assert len(lines) == 1 and "flocking-directed" in lines[0] and "Traceback" not in r.stderr


@pytest.mark.parametrize("args, what", [
    (["--vehicle", "9", "--connect", "udpin://127.0.0.1:1", "--swarm", "udp://127.0.0.1:2", "--start-at", "+5"], "--vehicle 9"),
    (["--vehicle", "1", "--connect", "udpin://127.0.0.1:1", "--swarm", "tcp://x", "--start-at", "+5"], "--swarm"),
    (["--vehicle", "1", "--connect", "udpin://127.0.0.1:1", "--swarm", "udp://127.0.0.1:2", "--start-at", "soon"], "--start-at"),
    (["--vehicle", "1", "--connect", "udpin://127.0.0.1:1", "--swarm", "udp://127.0.0.1:2", "--start-at", "+5",
      "--on-swarm-lost", "fly"], "--on-swarm-lost"),
])
def test_agent_bad_input_one_line(args, what):
    r = subprocess.run([sys.executable, "-m", "fleetctl", "agent", "missions/quickstart.yaml", *args],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = [l for l in r.stderr.splitlines() if l.strip()]
    assert len(lines) == 1 and what in lines[0] and "Traceback" not in r.stderr


def test_run_decentralized_bad_radio_one_line():
    r = subprocess.run([sys.executable, "-m", "fleetctl", "run", "missions/quickstart.yaml", "--decentralized",
                        "--radio-loss", "1.5"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = [l for l in r.stderr.splitlines() if l.strip()]
    assert len(lines) == 1 and "loss" in lines[0]
    r = subprocess.run([sys.executable, "-m", "fleetctl", "run", "missions/quickstart.yaml", "--radio-range", "5"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--decentralized" in r.stderr


def test_mock_radio_flags_bad_input():
    r = subprocess.run([sys.executable, "-m", "sitl_mock", "--vehicles", "2", "--radio-base-port", "45000",
                        "--radio-loss", "2"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--radio-loss" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = subprocess.run([sys.executable, "-m", "sitl_mock", "--vehicles", "2", "--radio-fault", "vehicle=0"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--radio-base-port" in r.stderr


def test_agents_planning_alone_get_distinct_form_up_layers():
    """Each agent plans its take-off alone; movers still get distinct layers above the fleet."""
    from fleetctl.runtime.plans import takeoff_plan

    alt = np.array([5.0, 5.5, 6.0])
    layers = []
    for k in range(3):
        plan = takeoff_plan(np.zeros((1, 3)), np.array([[10.0 * (k + 1), 0.0]]), 2, alt[k:k + 1],
                            np.zeros(1, dtype=bool), True, 0.5, 1.0, layer_offset=alt.max() - alt[k] + 1.5 * k)
        layers.append(float(plan.layer[0]))
    assert layers == [6.0 + 1.5, 6.0 + 3.0, 6.0 + 4.5]


def test_merge_tlogs_orders_by_time_and_skips_damage(tmp_path):
    """The merged tlog holds every agent's packets in time order; a damaged stretch in one file
    costs only that stretch, a missing file (an agent that never started) nothing."""
    from pymavlink.dialects.v20 import common as mav

    from fleetctl.agent.launch import merge_tlogs
    from fleetctl.logs.tlog import TlogWriter
    from fleetctl.logs.tlog_reader import TlogReader

    def packet(sysid, i):
        m = mav.MAVLink(None, srcSystem=sysid, srcComponent=1)
        return m.heartbeat_encode(6, 8, 0, i, 4).pack(m)

    t0 = 1.8e9
    paths = []
    for sysid in (1, 2, 3):
        w = TlogWriter(tmp_path / f"a{sysid}.tlog").open()
        for i in range(50):
            w.write(packet(sysid, i), t_wall=t0 + 0.01 * i + 0.003 * sysid)
        w.close()
        paths.append(tmp_path / f"a{sysid}.tlog")
    raw = bytearray(paths[1].read_bytes())
    raw[200:230] = b"\x00" * 30  # damage a stretch of agent 2's log
    paths[1].write_bytes(bytes(raw))
    n = merge_tlogs(paths + [tmp_path / "never-started.tlog"], tmp_path / "merged.tlog")
    ts, sys_ = [], []
    for b in TlogReader(tmp_path / "merged.tlog", messages=()).batches():
        ts.extend(b.ts_us.tolist())
        sys_.extend(b.sysid.tolist())
    assert n == len(ts)
    assert ts == sorted(ts)
    assert sys_.count(1) == 50 and sys_.count(3) == 50
    assert 45 <= sys_.count(2) < 50


@pytest.mark.parametrize("goal", [False, True])
def test_stop_broadcast_says_whether_the_goal_ended_the_flight(goal):
    from fleetctl.agent.swarm import stop_message

    rx = SwarmLink("udp://127.0.0.1:9", agent=2, sysid=2, ref=REF).open()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.sendto(stop_message(rx.mav, goal=goal), rx.sock.getsockname())
    end = time.monotonic() + 2.0
    while rx.stop_t is None and time.monotonic() < end:
        rx.poll()
        time.sleep(0.01)
    assert rx.stop_t is not None and rx.stop_goal is goal
    tx.close(), rx.close()


def test_radio_silence_is_elapsed_time_not_the_wall_clock(monkeypatch):
    """An agent judges its radio on the time since its last RADIO_STATUS on a monotonic clock:
    a step of the system's wall clock (NTP, a VM's clock sync) is no silence, and a radio that
    does go quiet is found on that clock."""
    from types import SimpleNamespace

    from fleetctl.agent.flight import AgentLoop
    from pymavlink.dialects.v20 import common as mavlink

    mono = {"t": 100.0}
    rx = SwarmLink("udp://127.0.0.1:9", agent=2, sysid=2, ref=REF, clock=lambda: mono["t"]).open()
    loop = SimpleNamespace(swarm=rx, opened_t=mono["t"], swarm_timeout=2.0)
    modem = mavlink.MAVLink(None, srcSystem=2, srcComponent=68)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        tx.sendto(modem.radio_status_encode(200, 200, 100, 20, 20, 0, 0).pack(modem), rx.sock.getsockname())
        end = time.monotonic() + 2.0
        while rx.radio_t is None and time.monotonic() < end:
            rx.poll()
            time.sleep(0.01)
        assert rx.radio_t == 100.0
        wall = time.time()
        monkeypatch.setattr(time, "time", lambda: wall + 30.0)   # the wall clock steps 30 s ahead
        mono["t"] += 0.5
        assert not AgentLoop.swarm_silent(loop)
        mono["t"] += 1.6                                          # 2.1 s since the last RADIO_STATUS
        assert AgentLoop.swarm_silent(loop)
    finally:
        tx.close(), rx.close()


def _formation_monitor():
    from fleetctl.agent.monitor import GroundMonitor

    m = load_mission("missions/formation_6.yaml")
    return m, GroundMonitor(m, "udp://127.0.0.1:9", REF, timeout_s=0.5)


def _hear(mon, p, v):
    mon.p3[:, :2], mon.p3[:, 2] = p, 5.0
    mon.v3[:, :2], mon.v3[:, 2] = v, 0.0
    mon.alive[:] = mon.ever[:] = True


def test_monitor_decides_the_fleet_goal_on_every_heard_agent_with_the_hold():
    """formation_6's goal (p_i − δ_i within 0.6 m, velocities within 0.5 m/s, held 3 s) on the
    heard states: reached once it held 3 s, as run's tracker; one agent off its corner resets it."""
    m, mon = _formation_monitor()
    off = np.asarray(m.model.offsets, float)
    centre = np.array([2.0, 1.0])
    at = off + centre
    z = np.zeros((6, 2))
    _hear(mon, np.asarray(m.model.agents.initial.position, float), z)
    for k in range(20):   # 1 s on the loose start ring: not met
        mon.tick(0.05 * k)
    assert mon.goal.since is None and not mon.goal_reached
    _hear(mon, at, z)
    t = 1.0
    while t < 3.9:   # 2.9 s in formation: not yet
        mon.tick(t)
        t += 0.05
    assert not mon.goal_reached
    far = at.copy()
    far[4] += [1.0, 0.0]   # one agent 1 m off its corner: spread 2·max ‖·‖ > 0.6 m
    _hear(mon, far, z)
    mon.tick(t)
    assert mon.goal.since is None and not mon.goal_reached
    _hear(mon, at, z)
    t0 = t + 0.05
    t = t0
    while not mon.goal_reached and t < t0 + 5.0:
        mon.tick(t)
        t += 0.05
    assert mon.goal_reached and mon.goal.reached_t == pytest.approx(t0 + 3.0, abs=0.06)
    assert [e["what"] for e in mon.events] == ["goal reached"]


def test_monitor_goal_leaves_out_an_agent_no_longer_heard():
    m, mon = _formation_monitor()
    off = np.asarray(m.model.offsets, float)
    p = off + [2.0, 1.0]
    p[2] += [3.0, 0.0]   # agent 3 far off its corner ...
    _hear(mon, p, np.zeros((6, 2)))
    mon.tick(0.0)
    mon.alive[2] = False   # ... and gone: the goal is the rest's, as run leaves out a lost vehicle
    t = 0.05
    while not mon.goal_reached and t < 5.0:
        mon.tick(t)
        t += 0.05
    assert mon.goal_reached and mon.goal.reached_t == pytest.approx(3.05, abs=0.06)


def test_agent_local_goal_is_on_its_own_and_heard_states_only():
    """An agent's view: itself and who it hears. Two agents agreeing on p − δ meet formation_6's
    goal locally while the unheard rest does not; reported, with who was heard."""
    from types import SimpleNamespace

    from fleetctl.agent.flight import AgentLoop
    from fleetctl.goal import GoalTracker

    m = load_mission("missions/formation_6.yaml")
    off = np.asarray(m.model.offsets, float)
    events = []
    loop = SimpleNamespace(goal_local=GoalTracker(m.model.goal), goal_local_heard=None, me=0,
                           offsets=off, ctx=SimpleNamespace(log=SimpleNamespace(event=lambda *a, **k: events.append((a, k)))))
    c = np.array([1.0, -1.0])
    nb = {1: Heard(2, 2, 0.0, off[1] + c, np.zeros(2))}
    t = 0.0
    while loop.goal_local.reached_t is None and t < 5.0:
        AgentLoop.local_goal(loop, t, off[0] + c, np.zeros(2), nb, None)
        t += 0.05
    assert loop.goal_local.reached_t == pytest.approx(3.0, abs=0.06) and loop.goal_local_heard == [2]
    assert events and events[0][0][0] == "goal met on the local view"
    # a heard neighbour off its corner: the local view does not meet it
    g2 = SimpleNamespace(**{**vars(loop), "goal_local": GoalTracker(m.model.goal)})
    nb_off = {1: Heard(2, 2, 0.0, off[1] + c + [1.0, 0.0], np.zeros(2))}
    for k in range(100):
        AgentLoop.local_goal(g2, 0.05 * k, off[0] + c, np.zeros(2), nb_off, None)
    assert g2.goal_local.reached_t is None


def test_monitor_figures_end_with_the_stop():
    """After a stop the agents land and fall silent: not gone agents, not lost edges."""
    m, mon = _formation_monitor()
    mon.open()
    try:
        mon.start_at = time.time() - 5.0
        p = np.asarray(m.model.agents.initial.position, float)
        _hear(mon, p, np.zeros((6, 2)))
        mon.stamp[:] = time.time()
        mon.tick(5.0)
        mon.send_stop()
        assert mon.duration == pytest.approx(5.0, abs=0.2)
        mon.stamp[:] = time.time() - 1.0   # every agent silent for 1 s (> the 0.5 s timeout)
        mon.poll()
        assert not mon.alive.any() and mon.gone == []
    finally:
        mon.close()


def test_monitor_hearing_gap_is_not_a_lost_link_but_leaving_the_radius_is():
    """The quick start's proximity graph (7 agents, sensing radius 8 m). An agent not heard for
    longer than the timeout, then heard again: a gap (in ``gaps``, not in ``lost``), and, as run's
    graph over the vehicles left, no link counted lost or added, and the graph over the agents
    heard stays connected (a CI run on a loaded machine once counted 19 lost links from such
    gaps). The same agent then 30 m out: its links are lost by the proximity rule."""
    from fleetctl.agent.monitor import GroundMonitor, _heard_edges
    from fleetctl.graph.neighbours import is_connected

    m = load_mission("missions/quickstart.yaml")
    mon = GroundMonitor(m, "udp://127.0.0.1:9", REF, timeout_s=0.5)
    mon.open()
    try:
        p = np.asarray(m.model.agents.initial.position, float)
        z = np.zeros_like(p)
        mon.start_at = time.time() - 1.0
        _hear(mon, p, z)
        mon.stamp[:] = time.time()
        t = 1.0
        for _ in range(5):
            mon.tick(t)
            t += 0.05
        nb = mon.topo.neighbours
        n0 = mon.stats.totals().edges_initial   # links (undirected: one per pair)
        # an agent whose removal leaves the rest connected, with links to lose
        k = next(k for k in range(7) if is_connected(_heard_edges(nb, np.arange(7) != k))
                 and np.any((nb.src == k) | (nb.dst == k)))
        deg = int(np.sum((nb.src == k) | (nb.dst == k))) // 2   # its links (an edge each way)
        mon.stamp[k] = time.time() - 1.0    # silent for 1 s (> 0.5 s)
        mon.poll()
        assert not mon.alive[k] and mon.gone == [k + 1] and mon.lost == [k + 1]
        for _ in range(5):
            mon.tick(t)
            t += 0.05
        mon.hear(Heard(k + 1, k + 1, time.time(), np.array([*p[k], 5.0]), np.zeros(3)))   # its next broadcast
        mon.stamp[:] = time.time()
        mon.poll()
        assert mon.alive.all() and mon.lost == [] and [g["vehicle"] for g in mon.gaps] == [k + 1]
        assert 0.9 < mon.gaps[0]["t_gone"] <= mon.gaps[0]["t_back"] < 5.0
        for _ in range(5):
            mon.tick(t)
            t += 0.05
        tot = mon.stats.totals()
        assert tot.edges_lost == 0 and tot.edges_added == 0 and tot.n_switches == 0, tot
        assert tot.connected is True and tot.edges_initial == tot.edges_final == n0
        far = p.copy()
        far[k] += 30.0
        _hear(mon, far, z)
        for _ in range(5):
            mon.tick(t)
            t += 0.05
        tot = mon.stats.totals()
        assert tot.edges_lost == deg and tot.edges_added == 0 and tot.connected is False, (tot, deg)
    finally:
        mon.close()


def _cleanup_raises(monkeypatch):
    """Nothing opens (the first step fails with a LinkError) and the first cleanup step raises."""
    from fleetctl.errors import LinkError
    from fleetctl.runtime.live import LiveView

    def no_ports(*a, **k):
        raise LinkError("no free UDP port range for the swarm radio")

    def stop(self):
        raise RuntimeError("cleanup failed")

    monkeypatch.setattr("fleetctl.agent.launch.free_udp_range", no_ports)
    monkeypatch.setattr("fleetctl.runtime.session.Session.open", no_ports)
    monkeypatch.setattr(LiveView, "stop", stop)


@pytest.mark.parametrize("entry", ["run_decentralized", "run_mission", "run_agent"])
@pytest.mark.parametrize("before", ["python", "ignored"])
def test_sigint_given_back_as_found_when_cleanup_raises(monkeypatch, tmp_path, entry, before):
    """A flight's Interrupt handler never outlives the flight: after a cleanup step that raised,
    SIGINT and SIGTERM are what they were before (Python's handler, or SIG_IGN inherited)."""
    import signal

    from fleetctl.agent.flight import AgentOptions, run_agent
    from fleetctl.agent.launch import run_decentralized
    from fleetctl.runtime.flight import run_mission
    from fleetctl.runtime.options import RunOptions

    _cleanup_raises(monkeypatch)
    m = load_mission("missions/quickstart.yaml")
    prev = signal.signal(signal.SIGINT, signal.default_int_handler if before == "python" else signal.SIG_IGN)
    try:
        found = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
        with pytest.raises(RuntimeError, match="cleanup failed"):
            if entry == "run_decentralized":
                run_decentralized(m, RunOptions(out=str(tmp_path), live="off"))
            elif entry == "run_mission":
                run_mission(m, RunOptions(out=str(tmp_path), live="off", figures=False))
            else:
                run_agent(m, AgentOptions(vehicle=1, connect="udpin://127.0.0.1:9", swarm="udp://127.0.0.1:9",
                                          start_at=None, out=str(tmp_path), origin=(47.4, 8.5, 488.0), live="off"))
        assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == found
    finally:
        signal.signal(signal.SIGINT, prev)


def test_run_decentralized_failure_still_writes_its_summary(tmp_path):
    """The mock refuses to start (a bad mock argument): one error line, exit non-zero, and
    summary.json is there with exit aborted and the reason (as `run` writes one)."""
    import json

    out = tmp_path / "o"
    r = subprocess.run([sys.executable, "-m", "fleetctl", "run", "missions/flock_3.yaml", "--decentralized",
                        "--live", "off", "--out", str(out), "--mock-arg", "--no-such-flag"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode != 0 and "Traceback" not in r.stderr, r.stderr
    errs = [l for l in r.stderr.splitlines() if l.startswith("error:")]
    assert len(errs) == 1, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["exit"] == "aborted" and s["message"], s["message"]
