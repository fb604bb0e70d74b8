"""tlog -> :class:`~fleetctl.logs.telemetry.Telemetry`, in two streaming passes.

Pass 1 (:func:`scan_tlog`) finds the vehicles (systems whose HEARTBEAT names a real autopilot,
or that send LOCAL_POSITION_NED; vehicles without LOCAL_POSITION_NED are placed by their
GLOBAL_POSITION_INT) and each one's local-frame origin (GPS_GLOBAL_ORIGIN, else
HOME_POSITION, else the mean (within 1 m of the median) over the first 200 pairs of GLOBAL_POSITION_INT and the
latest LOCAL_POSITION_NED before it, carried to the fix's time_boot_ms with its velocity), with ``fleetctl.link.frames`` (the project's only
ENU/NED/geodetic code). The mission frame's reference point is the origin of the lowest sysid
unless given. Pass 2 (:func:`tlog_telemetry`) converts every chunk to the mission frame.

Memory is bounded by the reader's chunk size plus O(vehicles).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterator

import numpy as np

from fleetctl.link import frames
from fleetctl.logs.telemetry import (ATT, MAV_AUTOPILOT_INVALID, MAV_MODE_FLAG_SAFETY_ARMED, MAV_TYPE_GCS,
                                     MODE, POS, SP, Telemetry, px4_mode_name)
from fleetctl.logs.tlog_reader import Batch, SkipStats, TlogReader

SCAN_MESSAGES = ("HEARTBEAT", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "HOME_POSITION", "GPS_GLOBAL_ORIGIN")
N_PAIRS = 200

# SET_POSITION_TARGET_LOCAL_NED type_mask ignore bits
MAV_FRAME_LOCAL_NED = 1


@dataclass
class TlogScan:
    """Result of pass 1.

    Attributes:
        vehicles: sorted sysids of the vehicles.
        origins: sysid -> GeoPoint of the vehicle's local origin (only those found).
        origin_source: sysid -> "gps_global_origin" | "home_position" | "global_local_pairs".
        autopilot: sysid -> MAV_AUTOPILOT of its heartbeat (PX4 = 12).
        t_first, t_last: first and last record time [s since 1970].
        n_records: records framed.
        stats: the reader's skip statistics.
    """

    vehicles: list[int]
    origins: dict
    origin_source: dict
    autopilot: dict
    t_first: float
    t_last: float
    n_records: int
    stats: SkipStats
    gcs: list[int] = field(default_factory=list)
    gps_only: list[int] = field(default_factory=list)
    first_fix: dict = field(default_factory=dict)
    clock_rate: dict = field(default_factory=dict)

    @property
    def time_scale(self) -> float:
        """How much faster than the log's (wall) clock the vehicles' clocks ran: the common slope
        of time_boot_ms against log time when every vehicle agrees within 3 % and it differs
        from 1 by more than 5 % (a simulation at ``--speed K``); else 1."""
        r = [v for v in self.clock_rate.values() if np.isfinite(v)]
        if not r:
            return 1.0
        med = float(np.median(r))
        if med > 0 and all(abs(x / med - 1) < 0.03 for x in r) and abs(med - 1) > 0.05:
            return med
        return 1.0

    def default_ref(self) -> frames.GeoPoint | None:
        """The mission frame's geodetic origin when none is given (as ``fleetctl run``): the
        local origin of the lowest sysid that has one, else the first GPS fix of a vehicle."""
        if self.origins:
            return self.origins[min(self.origins)]
        fixes = {s: g for s, g in self.first_fix.items() if s in self.vehicles}
        return fixes[min(fixes)] if fixes else None


def scan_tlog(path, chunk_bytes: int = 4 << 20, progress=None, reader=None) -> TlogScan:
    """Pass 1 over a tlog (see module docstring). ``progress(bytes_done, bytes_total)``;
    ``reader``: another source of batches decoding at least :data:`SCAN_MESSAGES` (e.g.
    :class:`~fleetctl.logs.tlog_networks.NetworkTlogReader`), default the file's."""
    reader = reader or TlogReader(path, SCAN_MESSAGES, chunk_bytes=chunk_bytes)
    autopilot: dict[int, int] = {}
    gcs: set[int] = set()
    lpos_sys: set[int] = set()
    gpo: dict[int, frames.GeoPoint] = {}
    home: dict[int, frames.GeoPoint] = {}
    pairs: dict[int, list[frames.GeoPoint]] = {}
    lp_last: dict[int, np.ndarray] = {}
    first_fix: dict[int, frames.GeoPoint] = {}
    boot: dict[int, list] = {}  # sysid -> [t_first, tb_first, t_last, tb_last, monotonic]
    t_first, t_last, n = np.inf, -np.inf, 0
    for b in reader.batches():
        if progress is not None:
            progress(reader.bytes_read, reader.stats.bytes_total)
        n += len(b)
        t_first = min(t_first, b.ts_us[0] * 1e-6)
        t_last = max(t_last, b.ts_us[-1] * 1e-6)
        m = b.messages
        hb = m.get("HEARTBEAT")
        if hb is not None:
            for s, ap, ty in zip(hb["sysid"].tolist(), hb["autopilot"].tolist(), hb["type"].tolist()):
                if ap != MAV_AUTOPILOT_INVALID and ty != MAV_TYPE_GCS:
                    autopilot.setdefault(s, ap)
                elif ty == MAV_TYPE_GCS:
                    gcs.add(s)
        lp = m.get("LOCAL_POSITION_NED")
        if lp is not None:
            lpos_sys.update(np.unique(lp["sysid"]).tolist())
            for s in np.unique(lp["sysid"]).tolist():
                x = lp[lp["sysid"] == s]
                tb = x["time_boot_ms"].astype(np.int64)
                e = boot.setdefault(s, [float(x["t"][0]), int(tb[0]), None, None, True])
                prev = e[3] if e[3] is not None else e[1]
                e[4] = e[4] and bool((np.diff(tb) >= 0).all()) and int(tb[0]) >= prev
                e[2], e[3] = float(x["t"][-1]), int(tb[-1])
        g = m.get("GPS_GLOBAL_ORIGIN")
        if g is not None:
            for r in g:
                gpo.setdefault(int(r["sysid"]), frames.GeoPoint.from_e7(int(r["latitude"]), int(r["longitude"]), int(r["altitude"])))
        h = m.get("HOME_POSITION")
        if h is not None:
            for r in h:
                s = int(r["sysid"])
                if s not in home:
                    hp = frames.GeoPoint.from_e7(int(r["latitude"]), int(r["longitude"]), int(r["altitude"]))
                    home[s] = frames.origin_from_home(hp, [float(r["x"]), float(r["y"]), float(r["z"])])
        gp = m.get("GLOBAL_POSITION_INT")
        if gp is not None:
            for s in np.unique(gp["sysid"]).tolist():
                if s not in first_fix:
                    r0 = gp[gp["sysid"] == s][0]
                    first_fix[s] = frames.GeoPoint.from_e7(int(r0["lat"]), int(r0["lon"]), int(r0["alt"]))
                if len(pairs.setdefault(s, [])) >= N_PAIRS:
                    continue
                gs = gp[gp["sysid"] == s]
                ls = lp[lp["sysid"] == s] if lp is not None else lp_last.get(s, lp)
                if s in lp_last and ls is not None:
                    ls = np.concatenate([lp_last[s], ls]) if ls is not lp_last[s] else ls
                if ls is None or ls.size == 0:
                    continue
                tb = ls["time_boot_ms"].astype(np.int64)
                for r in gs:
                    if len(pairs[s]) >= N_PAIRS:
                        break
                    # the latest LOCAL_POSITION_NED at or before this fix (by time_boot_ms),
                    # carried forward with its velocity: causal, so chunking does not matter
                    k = int(np.searchsorted(tb, int(r["time_boot_ms"]), side="right")) - 1
                    if k < 0:
                        continue
                    dt = (int(r["time_boot_ms"]) - int(tb[k])) * 1e-3
                    if dt > 0.1:
                        continue
                    L = ls[k]
                    local = np.array([L["x"] + L["vx"] * dt, L["y"] + L["vy"] * dt, L["z"] + L["vz"] * dt], float)
                    pairs[s].append(frames.origin_from_global_and_local(r["lat"] * 1e-7, r["lon"] * 1e-7,
                                                                       r["alt"] * 1e-3, local))
        if lp is not None:
            for s in np.unique(lp["sysid"]).tolist():
                lp_last[s] = lp[lp["sysid"] == s][-1:]
    vehicles = sorted((set(autopilot) | lpos_sys) - gcs)
    origins, source = {}, {}
    for s in vehicles:
        if s in gpo:
            origins[s], source[s] = gpo[s], "gps_global_origin"
        elif s in home:
            origins[s], source[s] = home[s], "home_position"
        elif pairs.get(s):
            # mean of the pairs within 1 m of their median: GLOBAL_POSITION_INT is quantised to
            # 1e-7 deg (~1 cm), which averaging over a moving vehicle reduces
            P = np.array([[o.lat, o.lon, o.alt] for o in pairs[s]])
            med = np.median(P, axis=0)
            near = np.abs(P[:, :2] - med[:2]).max(1) < 1e-5
            est = P[near].mean(0) if near.any() else med
            origins[s], source[s] = frames.GeoPoint(*map(float, est)), "global_local_pairs"
    gps_only = [s for s in vehicles if s not in lpos_sys and s in first_fix]
    clock_rate = {}
    for s, (t1, b1, t2, b2, mono) in boot.items():
        if s in vehicles and mono and t2 is not None and t2 - t1 >= 2.0:
            clock_rate[s] = (b2 - b1) * 1e-3 / (t2 - t1)
    for s in gps_only:
        source[s] = "global_position_int"
    return TlogScan(vehicles, origins, source, autopilot, float(t_first), float(t_last), n, reader.stats,
                    sorted(gcs), gps_only, first_fix, clock_rate)


def origins_enu(scan: TlogScan, ref: frames.GeoPoint | None = None, fallback: dict | None = None) -> dict:
    """sysid -> origin (3,) [m; mission ENU]. Vehicles without a geodetic origin use
    ``fallback[sysid]`` (e.g. the mission's ``flight.origins``) or zero."""
    fallback = fallback or {}
    if ref is None:
        ref = scan.default_ref()
    out = {}
    for s in scan.vehicles:
        if s in scan.origins and ref is not None:
            out[s] = frames.origin_enu_from_geo(ref, scan.origins[s])
        else:
            out[s] = np.asarray(fallback.get(s, np.zeros(3)), float)
    return out


def batch_to_telemetry(b: Batch, origin: dict, autopilot: dict, vehicles: set, gps_only=(), ref=None) -> Telemetry:
    tel = _batch_to_telemetry(b, origin, autopilot, vehicles, gps_only, ref)
    # records are in arrival order; a ground station's clock may step back a little
    for name in ("pos", "att", "mode", "sp"):
        a = getattr(tel, name)
        if a.size > 1 and (np.diff(a["t"]) < 0).any():
            setattr(tel, name, a[np.argsort(a["t"], kind="stable")])
    return tel


def _batch_to_telemetry(b: Batch, origin: dict, autopilot: dict, vehicles: set, gps_only=(), ref=None) -> Telemetry:
    """Convert one decoded :class:`Batch` to mission-frame :class:`Telemetry`.

    Vehicles in ``gps_only`` (no LOCAL_POSITION_NED in the log, e.g. a ground station's link at
    low rates) get their positions from GLOBAL_POSITION_INT projected from ``ref``.
    """
    tel = Telemetry()
    m = b.messages
    lp = m.get("LOCAL_POSITION_NED")
    gp = m.get("GLOBAL_POSITION_INT")
    if gps_only and ref is not None and gp is not None and gp.size:
        gp = gp[np.isin(gp["sysid"], list(gps_only))]
        gpos = np.empty(gp.size, POS)
        gpos["t"], gpos["vid"] = gp["t"], gp["sysid"]
        gpos["p"] = frames.ned_to_enu(frames.geo_to_ned(ref, gp["lat"] * 1e-7, gp["lon"] * 1e-7, gp["alt"] * 1e-3)).reshape(-1, 3)
        gpos["v"] = frames.ned_to_enu(np.stack([gp["vx"], gp["vy"], gp["vz"]], 1).astype(float) * 0.01)
        tel.pos = gpos
    if lp is not None and lp.size:
        keep = np.isin(lp["sysid"], list(vehicles))
        lp = lp[keep]
        pos = np.empty(lp.size, POS)
        pos["t"] = lp["t"]
        pos["vid"] = lp["sysid"]
        ned = np.stack([lp["x"], lp["y"], lp["z"]], axis=1).astype(float)
        vned = np.stack([lp["vx"], lp["vy"], lp["vz"]], axis=1).astype(float)
        org = np.array([origin.get(int(s), np.zeros(3)) for s in lp["sysid"]]).reshape(-1, 3)
        pos["p"] = frames.local_to_mission(ned, org)
        pos["v"] = frames.ned_to_enu(vned)
        if tel.pos.size:
            from fleetctl.logs.telemetry import concat

            pos = concat([tel.pos, pos], POS)
        tel.pos = pos
    at = m.get("ATTITUDE")
    if at is not None and at.size:
        at = at[np.isin(at["sysid"], list(vehicles))]
        a = np.empty(at.size, ATT)
        a["t"], a["vid"] = at["t"], at["sysid"]
        a["rpy"] = np.stack([at["roll"], at["pitch"], at["yaw"]], axis=1)
        tel.att = a
    hb = m.get("HEARTBEAT")
    if hb is not None and hb.size:
        # the autopilot's heartbeats only (not a gimbal's or a companion computer's)
        hb = hb[np.isin(hb["sysid"], list(vehicles)) & (hb["type"] != MAV_TYPE_GCS)
                & (hb["autopilot"] != MAV_AUTOPILOT_INVALID)]
        md = np.empty(hb.size, MODE)
        md["t"], md["vid"] = hb["t"], hb["sysid"]
        md["mode"] = [px4_mode_name(cm, autopilot.get(int(s), ap)) for cm, s, ap in
                      zip(hb["custom_mode"].tolist(), hb["sysid"].tolist(), hb["autopilot"].tolist())]
        md["armed"] = (hb["base_mode"] & MAV_MODE_FLAG_SAFETY_ARMED) != 0
        tel.mode = md
    sp = m.get("SET_POSITION_TARGET_LOCAL_NED")
    if sp is not None and sp.size:
        sp = sp[np.isin(sp["target_system"], list(vehicles)) & (sp["coordinate_frame"] == MAV_FRAME_LOCAL_NED)]
        out = np.empty(sp.size, SP)
        out["t"], out["vid"] = sp["t"], sp["target_system"]
        mask = sp["type_mask"].astype(np.int64)
        org = np.array([origin.get(int(s), np.zeros(3)) for s in sp["target_system"]]).reshape(-1, 3)
        P = frames.local_to_mission(np.stack([sp["x"], sp["y"], sp["z"]], 1).astype(float), org)
        V = frames.ned_to_enu(np.stack([sp["vx"], sp["vy"], sp["vz"]], 1).astype(float))
        A = frames.ned_to_enu(np.stack([sp["afx"], sp["afy"], sp["afz"]], 1).astype(float))
        # ignore bits are per NED axis (x north, y east, z down) -> ENU columns (1, 0, 2)
        for arr, bits in ((P, (1, 2, 4)), (V, (8, 16, 32)), (A, (64, 128, 256))):
            for ned_axis, enu_col in ((0, 1), (1, 0), (2, 2)):
                arr[(mask & bits[ned_axis]) != 0, enu_col] = np.nan
        A[(mask & 512) != 0] = np.nan  # force setpoints are not accelerations
        out["p"], out["v"], out["a"] = P, V, A
        tel.sp = out
    return tel


def tlog_telemetry(path, scan: TlogScan, origin: dict, chunk_bytes: int = 4 << 20,
                   reader: TlogReader | None = None, ref=None, time_scale: float = 1.0
                   ) -> Iterator[tuple[Telemetry, Batch]]:
    """Pass 2: yield (mission-frame Telemetry, raw Batch) per chunk. ``ref``: the mission frame's
    geodetic origin (default :meth:`TlogScan.default_ref`), for GPS-only vehicles. Times become
    ``t_first + (t - t_first) · time_scale`` (the vehicles' clock, see :attr:`TlogScan.time_scale`)."""
    reader = reader or TlogReader(path, chunk_bytes=chunk_bytes)
    vehicles = set(scan.vehicles)
    ref = ref or scan.default_ref()
    for b in reader.batches():
        tel = batch_to_telemetry(b, origin, scan.autopilot, vehicles, scan.gps_only, ref)
        if time_scale != 1.0:
            for name in ("pos", "att", "mode", "sp"):
                a = getattr(tel, name)
                if a.size:
                    a["t"] = scan.t_first + (a["t"] - scan.t_first) * time_scale
        yield tel, b
