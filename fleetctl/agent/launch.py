"""``fleetctl run MISSION --decentralized``: the mock (or the given vehicles), one ``fleetctl
agent`` process per vehicle, a ground monitor that only listens.

1. Refusals first (law needing global knowledge, bad vehicle numbers): one line, nothing started.
2. Without ``--connect``: the bundled mock with the mission's fleet and its swarm radio
   (``python -m sitl_mock ... --radio-base-port B --radio-monitor-port M``, the mission's
   ``network:`` with the command's overrides). With ``--connect`` (PX4 SITL, one URL per
   vehicle in agent order): a stand-alone radio (``python -m sitl_mock.radio``) whose range is
   measured on the positions the agents broadcast (no simulator truth there).
3. One ``fleetctl agent`` process per vehicle (``--start-at radio``, output in
   ``OUT/agent-K``), each in its own session (a terminal Ctrl-C reaches the launcher only) and
   ended with the launcher (PR_SET_PDEATHSIG).
4. The ground monitor (:class:`~fleetctl.agent.monitor.GroundMonitor`) listens; once every
   agent said it is formed up (it wrote ``OUT/agent-K/ready``), the launcher
   broadcasts the start time (now + :data:`START_MARGIN_S`) and is out of the loop from then
   on but for the mission's goal: each agent flies, ends (duration, stop broadcast, lost
   radio) and lands by itself. An agent that fails before the start makes the launcher
   broadcast a stop (the others land).
   The mission's ``goal:``: the monitor, which hears every agent, evaluates it on the fleet's
   broadcast states (the reasons are in :mod:`~fleetctl.agent.monitor`); once it held for its
   ``hold_s`` the launcher broadcasts a stop marked "goal" (repeated every
   :data:`STOP_REPEAT_S` while an agent process runs) and every agent ends with
   ended_by ``goal`` and lands; summary.json: ended_by ``goal``, ``goal_reached_t`` the
   monitor's time.
5. Ctrl-C: a stop broadcast and SIGINT to every agent (each lands its vehicle); a second
   Ctrl-C is passed on (the agents stop waiting for the landings).
6. ``OUT/summary.json`` with ``run``'s keys (the fleet figures from the monitor, the input
   figures from the agents' agent.json, ``agents``: each agent's exit and figures), and
   ``OUT/flight.tlog``: the agents' and the monitor's tlogs merged in time order.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import deque
from pathlib import Path

import numpy as np

from fleetctl.agent.flight import READY_FILE, check_agent_mission, network_of
from fleetctl.agent.monitor import GroundMonitor
from fleetctl.errors import FleetctlError, LinkError, UsageError
from fleetctl.jsonutil import json_safe
from fleetctl.link.frames import GeoPoint
from fleetctl.logs.tlog_reader import TlogReader
from fleetctl.runtime.context import Interrupt, agent_kinds
from fleetctl.runtime.live import LiveView
from fleetctl.runtime.options import EXIT_CODES, RunOptions, RunResult

START_MARGIN_S = 2.0
START_REPEAT_S = 0.25
STOP_REPEAT_S = 0.5


def _die_with_parent() -> None:  # pragma: no cover - runs in the child
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except Exception:
        pass


def free_udp_range(n: int, host: str = "127.0.0.1") -> int:
    """A base port with ``n`` consecutive free UDP ports."""
    import random

    for _ in range(300):
        base = random.randrange(20000, 60000 - n - 2)
        socks = []
        try:
            for p in range(base, base + n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind((host, p))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise LinkError("no free UDP port range for the swarm radio")


def radio_args(net: dict, base: int, monitor: int) -> list:
    """``python -m sitl_mock`` / ``sitl_mock.radio`` arguments of the radio model ``net``."""
    a = ["--radio-base-port", str(base), "--radio-monitor-port", str(monitor),
         "--radio-latency-ms", repr(float(net["latency_ms"])), "--radio-jitter-ms", repr(float(net["jitter_ms"])),
         "--radio-loss", repr(float(net["loss"]))]
    if net.get("range") is not None:
        a += ["--radio-range", repr(float(net["range"]))]
    if net.get("bandwidth_bps") is not None:
        a += ["--radio-bandwidth-bps", repr(float(net["bandwidth_bps"]))]
    return a


class AgentProcess:
    """One ``fleetctl agent`` child: its output lines (kept, and shown through ``say``)."""

    def __init__(self, k: int, cmd: list, out: Path, say):
        self.k, self.cmd, self.out = k, cmd, out
        self.lines: deque = deque(maxlen=400)
        out.mkdir(parents=True, exist_ok=True)
        (out / READY_FILE).unlink(missing_ok=True)
        self.logf = open(out / "agent.log", "w")
        env = dict(os.environ, PYTHONUNBUFFERED="1", COLUMNS="250")
        try:
            self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
                                         start_new_session=True, preexec_fn=_die_with_parent)
        except OSError as e:
            raise LinkError(f"cannot start agent {k} ({cmd[0]}): {e.strerror}") from None
        self.say = say
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            line = line.rstrip("\n")
            self.lines.append(line)
            self.logf.write(line + "\n")
            self.logf.flush()
            self.say(f"agent {self.k} | {line}")

    @property
    def ready(self) -> bool:
        """The agent is formed up and waits for the start broadcast (it wrote READY_FILE)."""
        return (self.out / READY_FILE).exists()

    def alive(self) -> bool:
        return self.proc.poll() is None

    def signal(self, sig) -> None:
        if self.alive():
            try:
                self.proc.send_signal(sig)
            except OSError:
                pass

    def last_line(self) -> str:
        return next((l for l in reversed(self.lines) if l.strip()), "")

    def summary(self) -> dict | None:
        try:
            return json.loads((self.out / "agent.json").read_text())
        except (OSError, ValueError):
            return None


def merge_tlogs(paths, dest: Path) -> int:
    """Merge tlogs in time order into ``dest`` (read with :class:`~fleetctl.logs.tlog_reader.TlogReader`:
    framed and CRC-checked, damage skipped); returns the number of packets. A missing file is
    left out (an agent that never started writes none)."""
    ts_parts, pk_parts = [], []
    for p in paths:
        if not Path(p).is_file():
            continue
        for b in TlogReader(p, messages=()).batches():
            ts_parts.append(b.ts_us)
            pk_parts.extend(b.packet(k) for k in range(len(b)))
    ts = np.concatenate(ts_parts) if ts_parts else np.zeros(0, np.int64)
    order = np.argsort(ts, kind="stable")
    with open(dest, "wb") as f:
        for k in order:
            f.write(int(ts[k]).to_bytes(8, "big"))
            f.write(pk_parts[k])
    return int(order.size)


def _stop_children(procs, mock, radio_proc) -> None:
    for a in procs:
        a.signal(signal.SIGTERM)
    for a in procs:
        try:
            a.proc.wait(10)
        except subprocess.TimeoutExpired:
            a.proc.kill()


def run_decentralized(mission, opts: RunOptions, *, network: dict | None = None, agent_args=(),
                      start_wait_s: float = 120.0, mission_path: str | None = None) -> RunResult:
    """Fly ``mission`` decentralised (see the module docstring). Returns a RunResult like ``run``.
    SIGINT/SIGTERM are this flight's (:class:`Interrupt`) until summary.json is written, and are
    given back as they were found whatever happens (a cleanup step that raises included)."""
    with Interrupt() as interrupt:
        return _run_decentralized(mission, opts, interrupt, network=network, agent_args=agent_args,
                                  start_wait_s=start_wait_s, mission_path=mission_path)


def _run_decentralized(mission, opts: RunOptions, interrupt: Interrupt, *, network, agent_args, start_wait_s,
                       mission_path) -> RunResult:
    N = mission.n_agents
    for k in range(1, N + 1):
        check_agent_mission(mission, k)
    if opts.connect and len(opts.connect) != N:
        raise UsageError(f"--decentralized --connect: give one URL per vehicle in agent order ({N}), got {len(opts.connect)}")
    if opts.speed != 1.0:
        raise UsageError("--decentralized flies in real time: --speed must be 1")
    net = network_of(mission, network)
    path = str(mission_path or mission.source)
    wall0 = time.monotonic()
    out = Path(opts.out) if opts.out else Path.cwd() / "runs" / time.strftime("%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    view = LiveView(opts.live if opts.live != "rich" else "plain")
    mock = radio_proc = monitor = None
    procs: list = []
    exit, message, ended_by = None, "", None
    tlog = None
    err = None
    view.start()
    try:
        base = free_udp_range(N + 1)
        rargs = radio_args(net, base, base + N)
        is_rover = agent_kinds(mission)
        if not opts.connect:
            from fleetctl.runtime.mockproc import DEFAULT_HOME, start_mock
            from fleetctl.runtime.session import spawn_positions

            spawn = spawn_positions(mission)
            order = np.concatenate([np.nonzero(~is_rover)[0], np.nonzero(is_rover)[0]])
            est = mission.model.flight.estimator
            params = {"COM_OF_LOSS_T": 1.0}
            params.update(opts.mock_params)
            nr = int(is_rover.sum())
            view.log(f"starting the bundled mock with its swarm radio: {N} vehicles, radio {net}")
            for attempt in range(3):  # a port found free can be taken by another process before the mock binds it
                try:
                    mock = start_mock(N - nr, spawn[order], speed=1.0, home=opts.origin or DEFAULT_HOME, params=params,
                                      extra_args=(["--estimator", est] if est else [])
                                      + ["--seed", str(int(mission.model.seed))] + rargs + list(opts.mock_args),
                                      signing_key_file=opts.signing_key, rovers=nr)
                    break
                except LinkError as e:
                    if "in use" not in str(e) or attempt == 2:
                        raise
                    base = free_udp_range(N + 1)
                    rargs = radio_args(net, base, base + N)
            pos = {int(a): i for i, a in enumerate(order)}
            urls = [mock.urls[pos[j]] for j in range(N)]
            home = mock.home
        else:
            urls = list(opts.connect)
            home = opts.origin
            if home is None:
                raise UsageError("--decentralized --connect: give --origin LAT,LON,ALT (the mission frame every agent uses)")
            cmd = [sys.executable, "-m", "sitl_mock.radio", "--vehicles", str(N)] + rargs
            radio_proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT,
                                          start_new_session=True, preexec_fn=_die_with_parent)
            time.sleep(0.5)
            if radio_proc.poll() is not None:
                raise LinkError("the swarm radio (python -m sitl_mock.radio) did not start")
        from fleetctl.logs.tlog import TlogWriter

        tlog = TlogWriter(out / "monitor.tlog").open()
        monitor = GroundMonitor(mission, f"udp://127.0.0.1:{base + N}", GeoPoint(*home), tlog=tlog,
                                timeout_s=float(mission.model.flight.lost_timeout_s), log=view.log).open()
        if opts.duration is not None:
            monitor.duration = float(opts.duration)
        for k in range(1, N + 1):
            cmd = [sys.executable, "-m", "fleetctl", "agent", path, "--vehicle", str(k), "--connect", urls[k - 1],
                   "--swarm", f"udp://127.0.0.1:{base + k - 1}", "--start-at", "radio",
                   "--origin", ",".join(repr(float(x)) for x in home), "--out", str(out / f"agent-{k}"),
                   "--live", "plain", "--wait", repr(float(opts.wait_s))]
            if opts.force:
                cmd.append("--force")
            if opts.duration is not None:
                cmd += ["--duration", repr(float(opts.duration))]
            if opts.formup == "skip":
                cmd += ["--formup", "skip"]
            if opts.signing_key:
                cmd += ["--signing-key", opts.signing_key]
            cmd += list(agent_args)
            procs.append(AgentProcess(k, cmd, out / f"agent-{k}", view.log if opts.live != "off" else (lambda s: None)))
        view.log(f"{N} agent processes started; waiting until every one is formed up")
        period = 1.0 / float(mission.model.flight.rate_hz)
        t_wait_end = time.monotonic() + start_wait_s
        started = False
        stop_sent = False
        goal_stop = False   # the monitor found the mission's goal reached and the stop went out
        last_stop = 0.0
        seen_int = 0
        last_line = last_start = 0.0
        while True:
            monitor.poll()
            if interrupt.count > seen_int:
                seen_int = interrupt.count
                exit, message = "interrupted", f"interrupted by {interrupt.signame}"
                monitor.send_stop()
                stop_sent = True
                for a in procs:
                    a.signal(signal.SIGINT)
            if mock is not None and not mock.alive():
                raise LinkError("the mock exited unexpectedly: " + next((l for l in reversed(mock.lines) if l.strip()), ""))
            live = [a for a in procs if a.alive()]
            if not live:
                break
            if not started:
                failed = [a for a in procs if not a.alive() and a.proc.returncode != 0]
                if failed and not stop_sent:
                    exit = exit or "aborted"
                    message = f"agent {failed[0].k} failed before the start: {failed[0].last_line()}"
                    monitor.send_stop()
                    stop_sent = True
                elif all(a.ready for a in live) and len(live) == len(procs) and not stop_sent:
                    t0 = time.time() + START_MARGIN_S
                    monitor.send_start(t0)
                    last_start = time.monotonic()
                    started = True
                    view.log(f"every agent formed up: start broadcast for t0 = now + {START_MARGIN_S:g} s")
                elif time.monotonic() > t_wait_end and not stop_sent:
                    exit, message = "aborted", f"not every agent formed up within {start_wait_s:g} s"
                    monitor.send_stop()
                    stop_sent = True
            else:
                t = time.time() - monitor.start_at
                if t < 0 and time.monotonic() - last_start >= START_REPEAT_S and not stop_sent:
                    monitor.send_start(monitor.start_at)  # again until t0: a copy may be lost
                    last_start = time.monotonic()
                if 0 <= t < monitor.duration:   # a stop ends it (GroundMonitor.send_stop)
                    monitor.tick(t)
                if monitor.goal_reached and not goal_stop:
                    goal_stop = True
                    if not stop_sent:
                        stop_sent = True
                        monitor.send_stop(goal=True)
                        last_stop = time.monotonic()
                        view.log(f"[monitor t={t:.1f}] the mission's goal held {monitor.goal.goal.hold_s:g} s: "
                                 "stop broadcast (goal)")
                elif goal_stop and time.monotonic() - last_stop >= STOP_REPEAT_S:
                    monitor.send_stop(goal=True)  # again while an agent flies: a copy may be lost
                    last_stop = time.monotonic()
                if time.monotonic() - last_line > 2.0 and t >= 0:
                    last_line = time.monotonic()
                    mp = monitor.stats.totals().min_pair
                    view.log(f"[monitor t={t:.1f}] heard {int(monitor.alive.sum())}/{N}, "
                             f"min pair {_fmt(mp if np.isfinite(mp) else None)} m"
                             + (f", {monitor.goal.progress(t)}" if monitor.goal is not None else ""))
            time.sleep(period)
        # all agents ended
        sums = [a.summary() for a in procs]
        exits = [None if s is None else s.get("exit") for s in sums]
        if exit is None:
            if all(e == "success" for e in exits):
                exit = "success"
                ends = {str((s or {}).get("ended_by")) for s in sums}
                # the goal's stop may reach an agent after its duration: the fleet ended on the goal
                ended_by = "goal" if goal_stop and "goal" in ends and ends <= {"goal", "duration"} else \
                    ends.pop() if len(ends) == 1 else ",".join(sorted(ends))
            else:
                exit = "aborted"
                bad = [f"agent {a.k}: {(s or {}).get('message') or a.last_line()}"
                       for a, s, e in zip(procs, sums, exits) if e != "success"]
                message = "; ".join(bad)
    except BaseException as e:  # a failure (the mock exited, a port taken) or a bug: the summary still gets written
        err = e
        exit = "aborted"
        message = "; ".join(x for x in (message, str(e) if isinstance(e, FleetctlError) else f"{type(e).__name__}: {e}")
                            if x)
    finally:
        view.stop()
        if procs:
            _stop_children([a for a in procs if a.alive()], mock, radio_proc)
        if monitor is not None:
            monitor.close()
        if tlog is not None:
            tlog.close()
        if radio_proc is not None and radio_proc.poll() is None:
            radio_proc.send_signal(signal.SIGINT)
            try:
                radio_proc.wait(5)
            except subprocess.TimeoutExpired:
                radio_proc.kill()
        if mock is not None:
            mock.stop()
    n_packets = merge_tlogs([out / f"agent-{a.k}" / "flight.tlog" for a in procs] + [out / "monitor.tlog"],
                            out / "flight.tlog")
    summ = decentral_summary(mission, monitor, procs, exit=exit or "aborted", message=message, ended_by=ended_by,
                             wall_s=time.monotonic() - wall0, net=net, tlog_packets=n_packets)
    (out / "summary.json").write_text(json.dumps(json_safe(summ), indent=2, allow_nan=False))
    if err is not None:
        raise err
    return RunResult(exit or "aborted", EXIT_CODES[exit or "aborted"], summ, out, message)


def _fmt(x) -> str:
    return "-" if x is None else f"{x:.3g}"


def decentral_summary(mission, monitor: GroundMonitor | None, procs, *, exit: str, message: str, ended_by,
                      wall_s: float, net: dict, tlog_packets: int) -> dict:
    """summary.json of ``run --decentralized``: ``run``'s keys (fleet figures from the monitor,
    input figures from the agents), ``agents`` (each agent's agent.json figures), ``network``."""
    from fleetctl.runtime.stats import FleetStats
    from fleetctl.sim.summary import RUN_KEYS, build_summary

    m = mission.model
    N, dim = mission.n_agents, int(m.dim)
    fl = m.flight
    stats = monitor.stats if monitor is not None else FleetStats.for_mission(mission)
    hist_t = monitor.hist_t if monitor is not None else []
    p = None if monitor is None or monitor.p_last is None else monitor.p_last
    v = None if monitor is None or monitor.v_last is None else monitor.v_last
    ctrl = None if monitor is None else monitor.ctrl
    leader = ctrl.leader(hist_t[-1]) if ctrl is not None and hist_t else None
    fin = np.ones(N, dtype=bool) if monitor is None else monitor.alive.copy()
    if p is not None and not fin.any():
        fin = np.ones(N, dtype=bool)
    sums = [a.summary() or {} for a in procs]
    common = build_summary(
        mission, stats.totals(), n_agents=N, dim=dim, duration_s=float(hist_t[-1]) if hist_t else 0.0,
        dt=1.0 / float(fl.rate_hz), steps=int(len(hist_t)), seed=int(m.seed), n_draws=1, record_every=1,
        p=None if p is None else p[fin], v=None if v is None else v[fin], leader=leader, agents=fin,
        theorem=None, wall_s=round(wall_s, 3),
        goal_reached_t=None if monitor is None or monitor.goal is None else monitor.goal.reached_t)
    mp = None if monitor is None or not np.isfinite(monitor.min_phys) else monitor.min_phys
    sep = {"min_physical_separation": mp, "min_separation_margined": None if mp is None else mp - 2.0 * float(fl.position_uncertainty),
           "separation_margin_m": 2.0 * float(fl.position_uncertainty), "min_true_separation": None, "truth_vehicles": 0}
    ratios = [s.get("max_input_ratio") for s in sums if s.get("max_input_ratio") is not None]
    if ratios:
        sep["max_input_ratio"] = max(ratios)
    if "clamp_engaged_steps" in RUN_KEYS:
        sep["clamp_engaged_steps"] = int(sum(int(s.get("clamp_engaged_steps") or 0) for s in sums))
    lat = [s.get("tick_latency_ms_p99") for s in sums if s.get("tick_latency_ms_p99") is not None]
    out = {
        **common.to_dict(RUN_KEYS, extra=sep),
        "exit": exit, "message": message, "ended_by": ended_by if exit == "success" else None,
        "setpoint_mode": fl.setpoint_mode, "rate_hz": float(fl.rate_hz), "clock": "wall",
        "loop": {"tick_latency_ms_p99": max(lat) if lat else None,
                 "late_setpoints": int(sum(int(s.get("late_setpoints") or 0) for s in sums))},
        "monitors": None,
        "lost_vehicles": [] if monitor is None else monitor.lost,
        "heard_gaps": [] if monitor is None else monitor.gaps,
        "links": [{"agent": a.k, "exit": s.get("exit"), "returncode": a.proc.returncode} for a, s in zip(procs, sums)],
        "events": [] if monitor is None else monitor.events[-200:],
        "ideal": None,
        "decentralized": True,
        "network": net,
        "tlog_packets": tlog_packets,
        "agents": [{k: s.get(k) for k in ("agent", "sysid", "exit", "ended_by", "message", "ticks", "max_input_ratio",
                                          "clamp_engaged_steps", "min_neighbour_distance", "neighbours_lost",
                                          "neighbours_gone", "neighbours_final", "late_setpoints",
                                          "tick_latency_ms_p99")} for s in sums],
    }
    return out
