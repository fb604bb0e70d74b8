"""The outer loop's pieces: statistics, phase timers, last guard, monitors and their decision."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fleetctl.mission import mission_from_dict
from fleetctl.runtime.law import flight_controller
from fleetctl.runtime.law import last_guard
from fleetctl.runtime.monitors import SeparationWatch, SepBreach, breach_decision, theorem_monitor
from fleetctl.runtime.stats import PHASES, FleetStats, PhaseTimes, TickTimes
from fleetctl.state import FleetState


def nb(pairs, n=6):
    """Neighbour set of directed edges (src, dst) among n agents."""
    src = np.array([s for s, _ in pairs], dtype=np.int32)
    dst = np.array([d for _, d in pairs], dtype=np.int32)
    return SimpleNamespace(src=src, dst=dst, n_agents=n)


@settings(max_examples=80, deadline=None)
@given(st.sets(st.tuples(st.integers(0, 5), st.integers(0, 5))), st.sets(st.tuples(st.integers(0, 5), st.integers(0, 5))))
def test_edge_changes_count_set_differences(a, b):
    s = FleetStats(directed=True)
    s.observe_graph(nb(sorted(a)))
    assert s.observe_topology(nb(sorted(b))) == (a != b)
    t = s.totals()
    assert (t.edges_lost, t.edges_added, t.n_switches) == (len(a - b), len(b - a), int(a != b))
    assert (t.edges_initial, t.edges_final) == (len(a), len(b))


def test_fleet_stats_edges_initial_final_and_undirected_pairs():
    s = FleetStats(directed=False)
    both = nb([(0, 1), (1, 0), (1, 2), (2, 1)], 3)
    s.observe_graph(both)
    t = s.totals()
    assert (t.edges_initial, t.edges_final, t.edges_lost, t.edges_added, t.n_switches) == (2, 2, 0, 0, 0)
    fewer = nb([(0, 1), (1, 0)], 3)
    assert s.observe_topology(fewer)
    t = s.totals()  # an undirected link counts once
    assert (t.edges_initial, t.edges_final, t.edges_lost, t.edges_added, t.n_switches) == (2, 1, 1, 0, 1)
    # a new topology object with the same edges is no switch
    assert not s.observe_topology(nb([(1, 0), (0, 1)], 3))
    assert s.totals().n_switches == 1
    # a new graph (after a lost vehicle) keeps the initial count and counts no edge change
    s.observe_graph(nb([(0, 1), (1, 0)], 2))
    t = s.totals()
    assert (t.edges_initial, t.edges_final, t.edges_lost, t.edges_added, t.n_switches) == (2, 1, 1, 0, 1)
    d = FleetStats(directed=True)
    d.observe_graph(both)
    assert d.totals().edges_initial == 4


def test_fleet_stats_energy_sigma_inputs_and_clamp():
    s = FleetStats()
    s.observe_graph(nb([(0, 1), (1, 0)], 2))
    t = s.totals()
    assert t.energy_initial is None and t.min_sigma is None and t.max_input_ratio is None
    for e in (3.0, 2.0, 2.5):
        s.observe_energy(e)
    t = s.totals()
    assert (t.energy_initial, t.energy_final) == (3.0, 2.5)
    assert t.energy_increase_max == pytest.approx(0.5)  # 2.5 above the interval's minimum 2.0
    s.observe_sigma(None)
    assert s.totals().min_sigma is None
    for x in (0.4, 0.7, 0.1):
        s.observe_sigma(x)
    assert s.totals().min_sigma == 0.1
    s.observe_inputs(np.array([[3.0, 4.0], [0.0, 1.0]]), np.array([2.0, 2.0]), clamped=True)
    s.observe_inputs(np.array([[0.0, 1.0], [0.0, 1.0]]), np.array([2.0, 2.0]), clamped=False)
    t = s.totals()  # the ratio of the law's input before the guard
    assert t.max_input_ratio == pytest.approx(2.5) and t.clamp_steps == 1


def test_tick_times_summary_and_phase_labels():
    tt = TickTimes()
    lat = np.linspace(0.001, 0.1, 100)
    tt.latency = list(lat)
    tt.work = list(2 * lat)
    tt.period = [0.001] + [0.05] * 99  # the first tick's Δt is not a period
    ph = PhaseTimes()
    for k, name in enumerate(PHASES):
        ph.add(name, (k + 1) * 0.1)
    s = tt.summary(ph, late_setpoints=2)
    assert s["ticks"] == 100 and s["late_setpoints"] == 2
    assert s["tick_latency_ms_p50"] == pytest.approx(np.percentile(lat, 50) * 1e3)
    assert s["tick_latency_ms_max"] == pytest.approx(100.0)
    assert s["tick_work_ms_p99"] == pytest.approx(np.percentile(2 * lat, 99) * 1e3)
    assert s["period_s_mean"] == pytest.approx(0.05) and s["period_s_std"] == pytest.approx(0.0, abs=1e-12)
    assert list(s["phase_ms_mean"]) == ["drain", "state", "law", "monitors_record", "send", "view"]
    assert s["phase_ms_mean"]["monitors_record"] == pytest.approx(1e3 * 0.4 / 100)
    empty = TickTimes().summary(PhaseTimes(), 0)
    assert empty["ticks"] == 0 and empty["phase_ms_mean"] is None and empty["tick_latency_ms_p99"] is None
    assert empty["period_s_mean"] is None
    with pytest.raises(KeyError):
        ph.add("monitors", 1.0)


def test_last_guard_scales_only_the_rows_over_their_bound():
    u = np.array([[3.0, 4.0], [0.3, 0.4], [0.0, 0.0]])
    b = np.array([1.0, 1.0, 1.0])
    g, clamped = last_guard(u, b)
    assert clamped
    np.testing.assert_allclose(g, [[0.6, 0.8], [0.3, 0.4], [0.0, 0.0]])
    np.testing.assert_allclose(u[0], [3.0, 4.0])  # the input is not modified
    same, c2 = last_guard(g, b * 2)
    assert same is g and not c2
    assert last_guard(u, None) == (u, False)


def test_separation_watch_reports_the_onset_once():
    w = SeparationWatch(1.0)
    far = np.array([[0, 0, 3.0], [2, 0, 3.0]])
    near = np.array([[0, 0, 3.0], [0.5, 0, 3.0]])
    assert w.update(0.0, far) == (2.0, None)
    d, b = w.update(0.1, near)
    assert d == pytest.approx(0.5) and isinstance(b, SepBreach) and b.t == 0.1
    assert "0.5 m apart (< 1 m)" in b.detail
    assert w.update(0.2, near)[1] is None      # still close: no second report
    w.update(0.3, far)
    assert w.update(0.4, near)[1] is not None  # a new onset
    # 3-D: vehicles stacked in altitude layers are apart
    assert w.update(0.5, np.array([[0, 0, 3.0], [0, 0, 5.0]]))[0] == pytest.approx(2.0)


def B(kind):
    return SimpleNamespace(kind=kind)


def test_breach_decision_acts_only_on_listed_kinds_and_geofence():
    act = ["separation", "geofence"]
    trig, hit = breach_decision([B("energy_increase"), B("separation")], act, False, "hold-all")
    assert [b.kind for b in trig] == ["separation"] and hit == ("hold-all", "safety breach: separation")
    trig, hit = breach_decision([B("energy_increase")], act, True, "land-all")
    assert trig == ["geofence"] and hit == ("land-all", "safety breach: geofence")
    assert breach_decision([B("energy_increase")], act, False, "hold-all") == ([], None)
    assert breach_decision([], ["separation"], True, "hold-all") == ([], None)  # geofence logged only
    trig, hit = breach_decision([B("separation")], act, True, "continue")
    assert len(trig) == 2 and hit is None


def test_theorem_monitor_energy_tap_keeps_the_value_the_monitor_used():
    m = mission_from_dict({"name": "f", "law": "flocking", "dim": 2, "duration": 1,
                           "agents": {"count": 3, "input_bound": 1.0, "sensing_radius": 3.0,
                                      "initial": {"position": [[0, 0], [1.5, 0], [0.7, 1.2]]}}})
    ctrl = flight_controller(m)
    st0 = FleetState(0.0, np.array([[0, 0], [1.5, 0], [0.7, 1.2]], float), np.zeros((3, 2)), np.zeros((3, 2)))
    topo = ctrl.init_topology(st0)
    mon, tap = theorem_monitor(ctrl, m)
    assert np.isnan(tap.value)
    mon.update(st0, topo, np.zeros((3, 2)))
    assert tap.value == pytest.approx(float(ctrl.energy(st0, topo, ctrl.leader(0.0))))
    # separation is the loop's job (physical positions): the monitor flags only coincident agents
    assert mon.min_separation == 0.0
