"""``fleetctl replay``: reconstruct a flight from its logs, summarise it, draw it, re-check it.

:func:`replay` accepts

- a ``.tlog`` (ours, QGroundControl's, MAVProxy's; any number of vehicles); a ``record.jsonl``
  next to it is used automatically (exact origins, mission, exact re-evaluation);
- a run directory holding ``flight.tlog`` and/or ``record.jsonl``;
- a ``record.jsonl`` alone;
- a PX4 ``.ulg`` (pyulog).

It streams the log (bounded memory: see :mod:`fleetctl.logs.accumulate`), writes
``OUT/summary.json`` and the figures, and optionally re-evaluates the law
(:mod:`fleetctl.logs.reevaluate`) and writes an animation. Positions are in the mission frame
(ENU, metres) with vehicles' local origins from the record header, else from the tlog's
GPS_GLOBAL_ORIGIN / HOME_POSITION / GLOBAL_POSITION_INT (``fleetctl.link.frames``), else from the
mission's ``flight.origins``, else zero. Times in outputs are seconds from the log's first sample.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fleetctl.errors import ReplayError
from fleetctl.jsonutil import json_safe
from fleetctl.link.frames import GeoPoint
from fleetctl.logs.accumulate import FleetAccumulator

ULOG_MAGIC = b"ULog\x01\x12\x35"


@dataclass
class Inputs:
    """Resolved input files: kind in {"tlog", "ulog", "record"} is the telemetry source."""

    kind: str
    path: Path
    tlog: Path | None = None
    record: Path | None = None
    ulog: Path | None = None


def resolve_inputs(path) -> Inputs:
    """Find what to read from a file or run directory (see module docstring)."""
    p = Path(path)
    if not p.exists():
        raise ReplayError(f"{p}: no such file or directory")
    if p.is_dir():
        tl, rec = p / "flight.tlog", p / "record.jsonl"
        tlogs = [tl] if tl.exists() else sorted(p.glob("*.tlog"))
        if tlogs:
            return Inputs("tlog", p, tlog=tlogs[0], record=rec if rec.exists() else None)
        if rec.exists():
            return Inputs("record", p, record=rec)
        ulgs = sorted(p.glob("*.ulg"))
        if ulgs:
            return Inputs("ulog", p, ulog=ulgs[0])
        raise ReplayError(f"{p}: directory holds no flight.tlog, record.jsonl or .ulg")
    with open(p, "rb") as f:
        head = f.read(16)
    if p.suffix == ".ulg" or head.startswith(ULOG_MAGIC):
        return Inputs("ulog", p, ulog=p)
    if p.suffix == ".jsonl" or head.lstrip().startswith(b"{"):
        return Inputs("record", p, record=p)
    rec = p.parent / "record.jsonl"
    return Inputs("tlog", p, tlog=p, record=rec if rec.exists() else None)


@dataclass
class ReplayResult:
    """Everything :func:`replay` found. ``acc`` holds the tracks and tick series."""

    summary: dict
    acc: FleetAccumulator
    inputs: Inputs
    t0: float
    sysids: list[int]
    out: Path | None = None
    files: list[str] = field(default_factory=list)


def _mission_from_header(header: dict):
    from fleetctl.mission.loader import mission_from_dict

    m = header.get("mission")
    if not isinstance(m, dict):
        return None
    try:
        return mission_from_dict(m, source=str(header.get("mission_path") or "record.jsonl:mission"))
    except Exception:
        return None


def _fleet_params(mission, n: int, radius):
    """(radius, mass, input_bound, dim) from the mission when it matches the fleet size."""
    mass = bounds = None
    dim = 3
    r = None if radius is None else float(radius)
    if mission is not None:
        dim = int(mission.model.dim)
        if mission.n_agents == n:
            mass = np.asarray(mission.mass, float)
            bounds = None if mission.input_bound is None else np.asarray(mission.input_bound, float)
            if r is None:
                rr = np.asarray(mission.radius, float)
                r = float(rr[0]) if np.allclose(rr, rr[0]) else rr
        elif r is None:
            rr = np.asarray(mission.radius, float)
            r = float(rr.min())
    return r, mass, bounds, dim


def replay(path, *, out=None, mission=None, radius: float | None = None, tick_dt: float | None = None,
           origin=None, time_base: str = "auto", animate: bool = False, reevaluate: bool = False, figures: bool = True, cap: int = 20000,
           chunk_bytes: int = 4 << 20, animate_format: str = "gif", export=None, log=None,
           progress=None) -> ReplayResult:
    """Replay a log (see module docstring) and return a :class:`ReplayResult`.

    Args:
        path: .tlog / .ulg / record.jsonl / run directory.
        out: output directory for summary.json and figures (None: nothing written).
        mission: a :class:`~fleetctl.mission.Mission` (default: the record's, if any). Gives
            the radii, masses, input bounds and dimension of the fleet metrics and the law of
            ``reevaluate``.
        radius: sensing radius r [m] for connectivity (overrides the mission's).
        tick_dt: fleet time-base step [s] (default: 1 / mission rate, else 0.1 s).
        origin: (lat [deg], lon [deg], alt [m AMSL]) of the mission frame's origin, as given to
            ``fleetctl run --origin`` (tlog without record only; default: like ``run``, the
            local origin of the first vehicle).
        time_base: ``auto`` (tlogs: the vehicles' clock when it ran at a different rate than the
            log's wall clock, i.e. a simulation at ``--speed K``; else the log's) or ``log``.
        animate: also write ``fleet.gif`` (or mp4) of the fleet with its graph edges.
        reevaluate: run the mission's law on the logged states (needs a mission).
        figures: write the PNG figures.
        export: path of an MCAP file to write the flight to (Foxglove's channels,
            :mod:`fleetctl.logs.foxglove`: every logged position sample, every setpoint, the
            fleet's graph and metrics at every tick), or None.
        log: ``log(str)`` for warnings; progress: ``progress(phase, done, total)`` (tlog bytes).
    Raises:
        ReplayError (exit 2) when nothing usable was found.
    """
    wall0 = time.perf_counter()
    inp = resolve_inputs(path)
    note = log or (lambda s: None)
    header = None
    if inp.record is not None:
        from fleetctl.logs.record_reader import read_header

        try:
            header = read_header(inp.record)
        except ReplayError as e:
            if inp.kind == "record":
                raise
            note(f"ignoring {inp.record}: {e}")
    if mission is None and header is not None:
        mission = _mission_from_header(header)
    if reevaluate and mission is None:
        raise ReplayError(f"{inp.path}: --reevaluate needs a mission (--mission FILE, or a record.jsonl with one)")
    if tick_dt is None:
        rate = None
        if header is not None and header.get("rate_hz"):
            rate = float(header["rate_hz"])
        elif mission is not None:
            rate = float(mission.model.flight.rate_hz)
        tick_dt = 1.0 / rate if rate else 0.1
    summary: dict = {"source": {"path": str(inp.path), "kind": inp.kind,
                                "tlog": str(inp.tlog) if inp.tlog else None,
                                "record": str(inp.record) if inp.record else None,
                                "ulog": str(inp.ulog) if inp.ulog else None},
                     "mission": None if mission is None else mission.model.name}
    reev = None

    nets = None
    if inp.kind == "tlog":
        from fleetctl.logs.tlog_networks import NetworkTlogReader, networks_of
        from fleetctl.logs.tlog_source import SCAN_MESSAGES, origins_enu, scan_tlog, tlog_telemetry

        # a run on several MAVLink networks: one tlog each, vehicles = offset + sysid
        nets = networks_of(header, inp.path) if inp.path.is_dir() else None
        if nets is not None:
            missing = [str(n.path) for n in nets if not n.path.exists()]
            if missing:
                raise ReplayError(f"{inp.path}: network tlog(s) missing: {', '.join(missing)}")
            summary["networks"] = [{"name": n.name, "offset": n.offset, "tlog": str(n.path)} for n in nets]
            summary["source"]["tlog"] = [str(n.path) for n in nets]
        scan = scan_tlog(inp.tlog, chunk_bytes=chunk_bytes,
                         progress=None if progress is None else (lambda d, t: progress("scan", d, t)),
                         reader=None if nets is None else NetworkTlogReader(nets, SCAN_MESSAGES, chunk_bytes))
        if not scan.vehicles:
            raise ReplayError(f"{inp.tlog}: nothing usable: no vehicle found ({scan.stats.line()})")
        sysids = list(scan.vehicles)
        fallback, src = {}, {}
        if header is not None:
            hv = header["vehicles"]
            vkey = "vehicle" if nets is not None else "sysid"  # fleet-wide numbers on networks
            order = [int(v.get(vkey, k + 1)) for k, v in enumerate(hv)]
            if len(set(order)) == len(order):
                sysids = order + [s for s in sysids if s not in order]
                for v in hv:
                    if v.get("origin_enu") is not None:
                        fallback[int(v[vkey])] = np.asarray(v["origin_enu"], float)
                        src[int(v[vkey])] = "record_header"
        elif mission is not None and mission.model.flight.origins:
            for k, o in enumerate(mission.model.flight.origins[: len(sysids)]):
                fallback[sysids[k]] = np.pad(np.asarray(o, float), (0, 3 - len(o)))

        ref = None
        if origin is not None:
            ref = GeoPoint(*map(float, origin))
        elif header is not None and header.get("reference"):
            ref = GeoPoint(*map(float, header["reference"]))
        elif src and any(s in scan.origins for s in src):
            # the record's origins are relative to a reference it does not name: the one that
            # puts a vehicle's geodetic origin (from the tlog) at its recorded origin_enu
            s0 = min(s for s in src if s in scan.origins)
            from fleetctl.link import frames

            ref = frames.reference_from_origin(scan.origins[s0], fallback[s0])
        ref = ref or scan.default_ref()
        org = origins_enu(scan, ref=ref, fallback=fallback)
        if src:  # the record's origins are what run used: prefer them
            org.update(fallback)
        origin_info = {str(s): {"origin_enu": np.asarray(org[s]).round(4).tolist(),
                                "source": src.get(s) or scan.origin_source.get(s) or ("mission" if s in fallback else "none")}
                       for s in sysids}
        r, mass, bounds, dim = _fleet_params(mission, len(sysids), radius)
        t0 = scan.t_first
        acc = FleetAccumulator(sysids, tick_dt=tick_dt, radius=r, mass=mass, input_bound=bounds, dim=dim,
                               cap=cap, tick_cap=min(4000, cap), t0=t0)
        exporter = _exporter(export, acc, ref, [{"sysid": s} for s in sysids], mission, header)
        if reevaluate and header is None:
            from fleetctl.logs.reevaluate import TlogReevaluator

            reev = TlogReevaluator(mission, sysids, tick_dt=tick_dt)
        stats = None
        from fleetctl.logs.tlog_reader import TlogReader

        reader = (TlogReader(inp.tlog, chunk_bytes=chunk_bytes) if nets is None
                  else NetworkTlogReader(nets, chunk_bytes=chunk_bytes))
        scale = scan.time_scale if time_base == "auto" else 1.0
        summary["time_scale"] = scale
        summary["vehicle_clock_rate"] = {str(k): round(v, 4) for k, v in scan.clock_rate.items()}
        for tel, _batch in tlog_telemetry(inp.tlog, scan, org, reader=reader, ref=ref, time_scale=scale):
            if progress is not None:
                progress("replay", reader.bytes_read, reader.stats.bytes_total)
            acc.add(tel)
            if exporter is not None:
                exporter.add(tel)
            if reev is not None:
                reev.add(tel)
        stats = reader.stats
        summary["skipped"] = {**stats.to_dict(), "line": stats.line()}
        summary["origins"] = origin_info
        summary["gcs_sysids"] = scan.gcs
        sysid_of = None
    elif inp.kind == "record":
        from fleetctl.logs.record_reader import RecordSource

        rs = RecordSource(inp.record)
        chunks = rs.chunks()
        first = next(chunks, None)
        header = rs.header
        N = len(header["vehicles"])
        sysids = [int(v.get("sysid", k + 1)) for k, v in enumerate(header["vehicles"])]
        r, mass, bounds, dim = _fleet_params(mission, N, radius)
        if mission is None:
            dim = 3
        t0 = float(first.pos["t"][0]) if first is not None and first.pos.size else 0.0
        acc = FleetAccumulator(list(range(N)), tick_dt=tick_dt, radius=r, mass=mass, input_bound=bounds,
                               dim=dim, cap=cap, tick_cap=min(4000, cap), t0=t0)
        ref = GeoPoint(*map(float, origin)) if origin is not None else (
            GeoPoint(*map(float, header["reference"])) if header.get("reference") else None)
        exporter = _exporter(export, acc, ref, [{"sysid": s, "link": v.get("link")} for s, v in
                                                zip(sysids, header["vehicles"])], mission, header)
        for tel in ([first] if first is not None else []):
            acc.add(tel)
            if exporter is not None:
                exporter.add(tel)
        for tel in chunks:
            acc.add(tel)
            if exporter is not None:
                exporter.add(tel)
        summary["skipped"] = {"record": rs.stats.to_dict(),
                              "line": f"kept {rs.stats.ticks} ticks; skipped {rs.stats.bad_lines} lines, {rs.stats.bad_bytes} bytes"}
        summary["events"] = rs.events[:100]
        summary["exit"] = rs.stats.ended
        sysid_of = lambda k: sysids[k]  # noqa: E731
    else:
        from fleetctl.logs.ulog import read_ulog

        tel, info = read_ulog(inp.ulog)
        sysids = [info.sysid]
        r, mass, bounds, dim = _fleet_params(mission, 1, radius)
        t0 = min([a["t"][0] for a in (tel.pos, tel.mode, tel.att, tel.sp) if a.size], default=0.0)
        acc = FleetAccumulator(sysids, tick_dt=tick_dt, radius=r, mass=mass, input_bound=bounds, dim=dim,
                               cap=cap, tick_cap=min(4000, cap), t0=t0)
        exporter = _exporter(export, acc, None if origin is None else GeoPoint(*map(float, origin)),
                             [{"sysid": info.sysid}], mission, header)
        acc.add(tel)
        if exporter is not None:
            exporter.add(tel)
        summary["ulog"] = info.to_dict()
        summary["skipped"] = {"file_corruption": info.file_corruption, "dropouts": info.dropouts,
                              "missing_topics": info.missing,
                              "line": ("file corruption detected by pyulog; " if info.file_corruption else "")
                              + f"{info.dropouts} dropouts ({info.dropout_ms} ms)"
                              + (f"; missing topics: {', '.join(info.missing)}" if info.missing else "")}
        sysid_of = None

    if exporter is not None:
        summary["export"] = exporter.close()
        if exporter.ch.loc is None:
            note(f"{summary['export']['path']}: no geodetic origin for this log (give --origin): "
                 "no /vehicle/*/location channels")
    notes = []
    if mission is not None and mission.n_agents != len(sysids):
        notes.append(f"the mission has {mission.n_agents} agents, the log {len(sysids)} vehicles: "
                     "masses and input bounds not used")
    if inp.kind == "tlog":
        unplaced = [s for s, o in summary["origins"].items() if o["source"] == "none"]
        if unplaced and len(sysids) > 1:
            notes.append(f"no local origin for sysid {', '.join(unplaced)} (no GPS origin, record or "
                         "flight.origins): placed at the mission origin, fleet metrics may be wrong")
    if summary.get("time_scale", 1.0) != 1.0:
        notes.append(f"the vehicles' clocks ran {summary['time_scale']:.3g}x faster than the log's wall clock "
                     "(a simulation at --speed): times are on the vehicles' clock (--log-time to keep the log's)")
    summary["notes"] = notes
    for n_ in notes:
        note(n_)
    usable = any(tr.samples or tr.n_mode_msgs or tr.att.n for tr in acc.tracks.values())
    if not usable:
        raise ReplayError(f"{inp.path}: nothing usable found ({summary['skipped']['line']})")

    vehicles = acc.vehicle_summaries(sysid_of, t0=t0)
    if nets is not None:
        # (network, sysid) of each fleet-wide vehicle number
        for d in vehicles:
            vid = d["sysid"]
            net = next((n for n in nets if n.offset < vid <= n.offset + 254), None)
            d["vehicle"] = vid
            if net is not None:
                d["network"], d["sysid"] = net.name, vid - net.offset
    t_last = max((tr.t_last for tr in acc.tracks.values() if tr.samples), default=t0)
    summary.update({"t0": t0, "duration_s": float(t_last - t0), "n_vehicles": len(vehicles),
                    "vehicles": vehicles})
    if len(vehicles) >= 2:
        summary.update(acc.fleet_summary())
    if reevaluate:
        from fleetctl.logs import reevaluate as rv

        if header is not None and inp.record is not None:
            summary["reevaluation"] = rv.reevaluate_record(inp.record, mission)
        elif reev is not None:
            summary["reevaluation"] = reev.result()
        else:
            raise ReplayError(f"{inp.path}: --reevaluate works on tlogs and mission records, not on {inp.kind}")
    res = ReplayResult(summary, acc, inp, t0, sysids)
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        res.out = out
        res.files.append(write_timeseries(res, out))
        if figures:
            from fleetctl.logs import figures as fig

            res.files += fig.write_figures(res, out)
        if animate:
            from fleetctl.logs import figures as fig

            res.files.append(fig.write_animation(res, out, fmt=animate_format))
        summary["files"] = list(res.files)
        summary["wall_s"] = time.perf_counter() - wall0
        with open(out / "summary.json", "w", encoding="utf-8") as f:
            json.dump(json_safe(summary), f, indent=2, allow_nan=False)
    summary["wall_s"] = time.perf_counter() - wall0
    return res


def _exporter(export, acc: FleetAccumulator, ref, meta: list, mission, header):
    """The MCAP export of ``replay(export=...)`` fed by ``acc``'s ticks, or None."""
    if export is None:
        return None
    from fleetctl.laws.obstacles import parse_obstacles
    from fleetctl.logs.foxglove import ReplayExport

    obstacles = parse_obstacles(mission.model.obstacles) if mission is not None else None
    kind = (header or {}).get("setpoint_mode", "velocity")
    ex = ReplayExport(export, acc.vids, ref=ref, labels=[f"sysid {m['sysid']}" for m in meta],
                      meta=[{k: v for k, v in m.items() if v is not None} for m in meta],
                      mass=acc.mass, bounds=acc.bounds, radius=acc.radius,
                      min_separation=float(mission.model.flight.min_separation) if mission is not None else 0.3,
                      obstacles=obstacles if obstacles else None, setpoint_kind=kind)
    acc.on_ticks = ex.ticks
    return ex


def write_timeseries(res: ReplayResult, out: Path) -> str:
    """``OUT/timeseries.npz``: the reconstructed (decimated, bounded) series, times [s from t0].

    Per vehicle k (sysid s, agent order): ``v{s}_t`` (M,), ``v{s}_p`` (M, 3) [m, ENU],
    ``v{s}_v`` (M, 3) [m/s], ``v{s}_att_t``, ``v{s}_rpy`` (roll, pitch, yaw [rad]),
    ``v{s}_sp_t``, ``v{s}_sp_p``, ``v{s}_sp_v``, ``v{s}_sp_a`` (setpoints, NaN = unset),
    ``v{s}_mode_t``, ``v{s}_mode``, ``v{s}_armed``; fleet time base: ``tick_t`` (K,),
    ``tick_p`` (K, N, 3), ``tick_min_sep``, ``tick_lambda2``, ``tick_connected``,
    ``tick_vel_spread``, ``tick_input_ratio``, ``tick_n_alive``; ``sysids`` (N,).
    """
    acc, t0 = res.acc, res.t0
    arrays: dict = {"sysids": np.asarray(res.sysids)}
    for k, v in enumerate(acc.vids):
        tr = acc.tracks[v]
        s = res.sysids[k]
        d = tr.pos.data
        arrays.update({f"v{s}_t": d["t"] - t0, f"v{s}_p": d["p"], f"v{s}_v": d["v"]})
        a = tr.att.data
        arrays.update({f"v{s}_att_t": a["t"] - t0, f"v{s}_rpy": a["rpy"]})
        sp = tr.sp.data
        arrays.update({f"v{s}_sp_t": sp["t"] - t0, f"v{s}_sp_p": sp["p"], f"v{s}_sp_v": sp["v"], f"v{s}_sp_a": sp["a"]})
        arrays.update({f"v{s}_mode_t": np.array([m[0] - t0 for m in tr.modes]),
                       f"v{s}_mode": np.array([m[1] for m in tr.modes], dtype=str),
                       f"v{s}_armed": np.array([m[2] for m in tr.modes], dtype=bool)})
    tk = acc.ticks.data
    arrays.update({"tick_t": tk["t"] - t0, "tick_p": tk["p"], "tick_min_sep": tk["min_sep"],
                   "tick_lambda2": tk["lambda2"], "tick_connected": tk["connected"],
                   "tick_vel_spread": tk["vel_spread"], "tick_input_ratio": tk["input_ratio"],
                   "tick_n_alive": tk["n_alive"]})
    np.savez_compressed(out / "timeseries.npz", **arrays)
    return "timeseries.npz"


