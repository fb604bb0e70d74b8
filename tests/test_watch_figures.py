"""The figures ``fleetctl run --out`` draws at the end, from the run's own record; a failure
there is an event, never an exit code; the run command's new options reach RunOptions."""

from __future__ import annotations


import numpy as np
import pytest
from PIL import Image

from fleetctl.mission import mission_from_dict

FLOCK = {
    "name": "flock4-fig", "law": "flocking", "dim": 2, "duration": 4.0,
    "agents": {"count": 4, "input_bound": [1.0, 1.5, 2.0, 1.0], "sensing_radius": 3.0,
               "initial": {"position": [[0, 0], [1.6, 0], [0, 1.6], [1.6, 1.6]],
                           "velocity": [[0.5, 0], [0, 0.3], [-0.2, 0], [0, 0]]}},
    "leader": {"position": [1, 1], "velocity": [0.3, 0.0], "informed": [1, 3]},
}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    from fleetctl.logs.synth import write_synthetic_flight

    mission = mission_from_dict(FLOCK)
    d = tmp_path_factory.mktemp("fig_flight")
    info = write_synthetic_flight(d, mission, rate_hz=20.0, tlog=False)
    return d, mission, info


def test_run_figures_from_the_record_with_the_ideal_run(recorded):
    from fleetctl.logs.run_figures import read_flight, write_run_figures
    from fleetctl.sim import simulate
    from fleetctl.state import FleetState

    d, mission, info = recorded
    series, acc = read_flight(d / "record.jsonl", mission)
    assert len(series.t) == info["ticks"] and series.p.shape == (info["ticks"], 4, 2)
    assert np.allclose(series.u, info["u"], atol=1e-5)
    p0 = series.p[0]
    ideal = simulate(mission, duration=float(series.t[-1]), state=FleetState(0.0, p0, series.v[0]), record_every=1)
    files = write_run_figures(d / "record.jsonl", d, mission, ideal_result=ideal,
                              ideal={"distance_rms_m": 0.01, "distance_max_m": 0.02}, min_physical=1.2)
    assert files == ["trajectories.png", "inputs.png", "separation.png", "ideal.png", "errors.png"]
    for f in files:
        im = Image.open(d / f)
        assert im.size[0] > 500 and im.size[1] > 300
        # not a blank canvas: the figure has drawn pixels of several colours
        assert len(set(map(tuple, np.asarray(im.convert("RGB")).reshape(-1, 3)[::97].tolist()))) > 20, f
    # the separation series covers every tick; its minimum is the flight's
    tk = acc.ticks.data
    assert tk.size == info["ticks"]
    dmin = min(float(np.min([np.linalg.norm(p[i] - p[j]) for i in range(4) for j in range(i)])) for p in series.p)
    assert np.nanmin(tk["min_sep"]) == pytest.approx(dmin, rel=1e-9)


def test_a_failing_figure_is_an_event_not_an_error(tmp_path):
    from fleetctl.runtime.figures import flight_figures

    class Log:
        events = []

        def event(self, what, vehicle=None, detail=None, show=True):
            self.events.append((what, detail))

    log = Log()
    out = flight_figures(mission_from_dict(FLOCK), tmp_path, None, log)   # no record there
    assert "error" in out and out["wall_s"] >= 0
    assert log.events[0][0] == "figures failed" and "exit code is unchanged" in log.events[0][1]


def test_run_options_from_the_command_line(monkeypatch, tmp_path):
    import fleetctl.runtime.flight as flight
    from fleetctl.cli.run import run_command
    from fleetctl.errors import UsageError
    from fleetctl.runtime.options import RunResult

    seen = {}

    def fake(mission, opts):
        seen["opts"] = opts
        return RunResult("success", 0, {"steps": 1}, tmp_path)

    monkeypatch.setattr(flight, "run_mission", fake)
    mp = tmp_path / "m.yaml"
    import json

    mp.write_text(json.dumps(FLOCK))
    args = dict(connect=[], out=None, speed=1.0, clock="auto", force=False, duration=None, wait=1.0,
                signing_key=None, origin=None, live="off", formup="auto", mock_args=[])
    assert run_command(mp, **args, mirror=["udpout://127.0.0.1:14551", "udpout://127.0.0.1:14552?links=0"],
                       mirror_commands=True, foxglove="0.0.0.0:9000", figures=False) == 0
    o = seen["opts"]
    assert o.mirror == ["udpout://127.0.0.1:14551", "udpout://127.0.0.1:14552?links=0"] and o.mirror_commands
    assert o.foxglove == ("0.0.0.0", 9000) and o.figures is False
    run_command(mp, **args)
    o = seen["opts"]
    assert o.mirror == [] and not o.mirror_commands and o.foxglove is None and o.figures is True
    with pytest.raises(UsageError, match="--mirror http://x:1"):
        run_command(mp, **args, mirror=["http://x:1"])
    with pytest.raises(UsageError, match="--mirror-commands"):
        run_command(mp, **args, mirror_commands=True)
