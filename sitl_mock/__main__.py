"""``python -m sitl_mock``: run a fleet of mock PX4 vehicles until Ctrl-C (or --duration).

Prints one line per vehicle once its sockets are bound (system id, type, API and GCS ports),
then a live status line (rewritten in place on a terminal; a plain line every 5 s otherwise).
Bad arguments: one line naming the option, exit code 2; a port already in use: exit code 1.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import time

__all__ = ["main", "build_parser", "config_from_args"]


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, no usage dump
        raise _UsageError(message)


class _UsageError(Exception):
    pass


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="python -m sitl_mock",
                description="A PX4-faithful multi-vehicle SITL mock speaking MAVLink 2 over UDP.")
    p.add_argument("--vehicles", type=int, default=1, help="number of quadrotors (default 1)")
    p.add_argument("--rovers", type=int, default=0, help="number of differential-drive rovers after the quads")
    p.add_argument("--spawn", type=str, default=None,
                   help='ENU spawn positions from home, "x,y,z;x,y,z;..." (m), one per vehicle')
    p.add_argument("--spacing", type=float, default=2.0, help="spacing along east when --spawn is not given (m)")
    p.add_argument("--speed", type=float, default=1.0, help="sim seconds per wall second (default 1)")
    p.add_argument("--physics-hz", type=float, default=250.0)
    p.add_argument("--loss", type=float, default=0.0, help="packet loss probability on every link")
    p.add_argument("--latency-ms", type=float, default=0.0)
    p.add_argument("--jitter-ms", type=float, default=0.0)
    p.add_argument("--fault", action="append", default=[], metavar="SPEC",
                   help='per-vehicle fault, e.g. "vehicle=2,link=api,loss=0.3" or '
                        '"vehicle=1,silent_from=20,silent_for=5" or "vehicle=0,dies_at=30" or '
                        '"vehicle=0,link=gcs,down_from=10,down_for=3" (vehicle 0-based, times in sim s)')
    p.add_argument("--signing-key", type=str, default=None, metavar="FILE",
                   help="MAVLink 2 signing key file (64 hex characters or 32 raw bytes)")
    p.add_argument("--api-base-port", type=int, default=14540)
    p.add_argument("--local-base-port", type=int, default=14580)
    p.add_argument("--gcs-port", type=int, default=14550)
    p.add_argument("--gcs-local-base-port", type=int, default=18570)
    p.add_argument("--sysid-wrap", type=int, default=240, metavar="K",
                   help="system ids 1..K, then again from 1 (default 240; up to 254: one network of K vehicles with unique ids)")
    p.add_argument("--bind", type=str, default="0.0.0.0", help="local address to bind (default 0.0.0.0, as PX4)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="any PX4 parameter for every vehicle, as PX4_PARAM_<NAME> at boot, e.g. "
                        "COM_OF_LOSS_T=1.5 (repeatable)")
    p.add_argument("--home", type=str, default="47.397742,8.545594,488.0", help="lat,lon,alt of the common home")
    p.add_argument("--wind", type=str, default="0,0,0", help="mean wind north,east,down (m/s)")
    p.add_argument("--gust", type=float, default=0.0, help="gust standard deviation (m/s)")
    p.add_argument("--noise", type=float, default=0.0, help="telemetry position noise std (m)")
    p.add_argument("--duration", type=float, default=None, help="stop after this many wall seconds")
    p.add_argument("--seed", type=int, default=0,
                   help="randomness of faults, disturbances and estimate errors (default 0)")
    p.add_argument("--estimator", choices=("tuned", "px4-default", "ideal"), default="tuned",
                   help="EKF2 estimate-error profile measured on PX4 SIH: tuned (default, matched "
                        "EKF2), px4-default (PX4 out of the box: drifts), ideal (exact states)")
    p.add_argument("--estimator-shared", type=float, default=0.0, metavar="KAPPA",
                   help="fraction 0..1 of the estimate errors' noise the fleet shares, as PX4 SIH "
                        "instances share one noise seed (default 0: independent vehicles, as a real "
                        "fleet; 0.7 measured on SIH fleets booted 3 s apart)")
    p.add_argument("--estimator-stagger", type=float, default=3.3, metavar="S",
                   help="with --estimator-shared: vehicle i's delay on the shared noise, i * S (s; "
                        "PX4 SIH's boot offsets; default 3.3)")
    r = p.add_argument_group("swarm radio (vehicle-to-vehicle network, sitl_mock.radio)")
    r.add_argument("--radio-base-port", type=int, default=None,
                   help="enable the swarm radio: vehicle i's modem is UDP port BASE+i (default: no radio)")
    r.add_argument("--radio-range", type=float, default=None, help="communication range (m, true positions; default unlimited)")
    r.add_argument("--radio-latency-ms", type=float, default=0.0, help="one-way delay (ms)")
    r.add_argument("--radio-jitter-ms", type=float, default=0.0, help="delay spread, uniform +- (ms)")
    r.add_argument("--radio-loss", type=float, default=0.0, help="loss probability per message and receiver")
    r.add_argument("--radio-bandwidth-bps", type=float, default=None, help="channel limit per sender (bit/s)")
    r.add_argument("--radio-monitor-port", type=int, default=None,
                   help="ground monitor port: hears every broadcast; what it sends reaches every vehicle")
    r.add_argument("--radio-fault", action="append", default=[], metavar="SPEC",
                   help='cut a vehicle\'s radio, e.g. "vehicle=2,down_from=20" or "vehicle=0,down_from=5,down_for=3" '
                        "(vehicle 0-based, sim s)")
    return p


def _radio_fault(spec: str, n: int) -> dict:
    kw = {}
    for item in spec.split(","):
        if "=" not in item:
            raise _UsageError(f"--radio-fault: expected key=value items, got {item!r} in {spec!r}")
        k, v = (s.strip() for s in item.split("=", 1))
        if k not in ("vehicle", "down_from", "down_for"):
            raise _UsageError(f"--radio-fault: unknown key {k!r}")
        try:
            kw[k] = int(v) if k == "vehicle" else float(v)
        except ValueError:
            raise _UsageError(f"--radio-fault: {k} must be a number, got {v!r}") from None
    if "vehicle" not in kw:
        raise _UsageError(f"--radio-fault: missing vehicle= in {spec!r}")
    if not 0 <= kw["vehicle"] < n:
        raise _UsageError(f"--radio-fault: vehicle {kw['vehicle']} outside 0..{n - 1}")
    return kw


def radio_from_args(args, cfg):
    """RadioConfig + fault list, or (None, []) without --radio-base-port (raises _UsageError)."""
    from .radio import RadioConfig

    if args.radio_base_port is None:
        if args.radio_fault:
            raise _UsageError("--radio-fault needs the radio (--radio-base-port)")
        return None, []
    rc = RadioConfig(n=cfg.n, base_port=args.radio_base_port, bind_host=args.bind if args.bind != "0.0.0.0" else "127.0.0.1",
                     range_m=args.radio_range, latency_ms=args.radio_latency_ms, jitter_ms=args.radio_jitter_ms,
                     loss=args.radio_loss, bandwidth_bps=args.radio_bandwidth_bps,
                     monitor_port=args.radio_monitor_port, seed=args.seed,
                     sysids=[cfg.sysid(i) for i in range(cfg.n)])
    try:
        rc.validate()
    except ValueError as e:
        raise _UsageError(str(e)) from None
    return rc, [_radio_fault(s, cfg.n) for s in args.radio_fault]


def _floats(text: str, k: int, what: str) -> tuple:
    parts = [s.strip() for s in text.split(",")]
    try:
        vals = tuple(float(s) for s in parts)
    except ValueError:
        raise _UsageError(f"{what}: expected {k} comma-separated numbers, got {text!r}") from None
    if len(vals) != k or not all(math.isfinite(v) for v in vals):
        raise _UsageError(f"{what}: expected {k} comma-separated finite numbers, got {text!r}")
    return vals


def _fault(spec: str) -> dict:
    kw = {}
    for item in spec.split(","):
        if "=" not in item:
            raise _UsageError(f"--fault: expected key=value items, got {item!r} in {spec!r}")
        k, v = (s.strip() for s in item.split("=", 1))
        if k == "link":
            kw[k] = v
        elif k == "vehicle":
            try:
                kw[k] = int(v)
            except ValueError:
                raise _UsageError(f"--fault: vehicle must be an integer, got {v!r}") from None
        elif k in ("loss", "latency_ms", "jitter_ms", "down_from", "down_for", "silent_from",
                   "silent_for", "dies_at"):
            try:
                kw[k] = float(v)
            except ValueError:
                raise _UsageError(f"--fault: {k} must be a number, got {v!r}") from None
        else:
            raise _UsageError(f"--fault: unknown key {k!r}")
    if "vehicle" not in kw:
        raise _UsageError(f"--fault: missing vehicle= in {spec!r}")
    return kw


def config_from_args(args):
    """MockConfig + fault list from parsed arguments (raises _UsageError / ConfigError)."""
    from .fleet import MockConfig, load_signing_key

    n = args.vehicles + args.rovers
    spawn = None
    if args.spawn:
        items = [s for s in args.spawn.split(";") if s.strip()]
        spawn = [_floats(s, 3, "--spawn") for s in items]
        if len(spawn) != n:
            raise _UsageError(f"--spawn: {len(spawn)} positions given for {n} vehicles")
    params = {}
    for item in args.param:
        if "=" not in item:
            raise _UsageError(f"--param: expected NAME=VALUE, got {item!r}")
        k, v = (s.strip() for s in item.split("=", 1))
        try:
            params[k] = float(v)
        except ValueError:
            raise _UsageError(f"--param {k}: expected a number, got {v!r}") from None
    key = load_signing_key(args.signing_key) if args.signing_key else None
    cfg = MockConfig(
        n_quads=args.vehicles, n_rovers=args.rovers, spawn_enu=spawn, spacing=args.spacing,
        api_base_port=args.api_base_port, local_base_port=args.local_base_port,
        gcs_port=args.gcs_port, gcs_local_base_port=args.gcs_local_base_port, bind_host=args.bind,
        speed=args.speed, physics_hz=args.physics_hz, home=_floats(args.home, 3, "--home"),
        params=params, signing_key=key, loss=args.loss, latency_ms=args.latency_ms,
        jitter_ms=args.jitter_ms, wind_ned=_floats(args.wind, 3, "--wind"), gust_m_s=args.gust,
        noise_pos_m=args.noise, seed=args.seed, estimator=args.estimator,
        estimator_shared=args.estimator_shared, estimator_stagger_s=args.estimator_stagger,
        sysid_wrap=args.sysid_wrap)
    cfg.validate()
    faults = [_fault(s) for s in args.fault]
    for f in faults:
        if not (0 <= f["vehicle"] < n):
            raise _UsageError(f"--fault: vehicle {f['vehicle']} outside 0..{n - 1}")
        if f.get("link") not in (None, "api", "gcs"):
            raise _UsageError(f"--fault: link must be api or gcs, got {f['link']!r}")
    return cfg, faults


def _status(fleet) -> str:
    ap = fleet.ap
    armed = int(ap.armed.sum())
    air = int((~fleet.landed()).sum())
    off = int((ap.mode == 4).sum())
    c = fleet.counters()
    rtf = fleet.real_time_factor
    rtf_s = "--" if not math.isfinite(rtf) else f"{rtf:.2f}x"
    return (f"t={fleet.t:8.1f}s  rt={rtf_s}  armed={armed}/{fleet.n}  in_air={air}  offboard={off}  "
            f"rx={c['api.rx_messages'] + c['gcs.rx_messages']}  bad={c['api.rx_bad'] + c['gcs.rx_bad']}  "
            f"badsig={c['api.rx_bad_signature'] + c['gcs.rx_bad_signature']}  "
            f"rejected_sp={c['rejected_setpoints']}")


def main(argv=None) -> int:
    from .fleet import ConfigError, MockFleet

    try:
        args = build_parser().parse_args(argv)
        cfg, faults = config_from_args(args)
        rcfg, rfaults = radio_from_args(args, cfg)
    except (_UsageError, ConfigError) as exc:
        print(f"sitl_mock: error: {exc}", file=sys.stderr)
        return 2
    fleet = MockFleet(cfg)
    try:
        fleet.start()
    except OSError as exc:
        print(f"sitl_mock: error: {exc.strerror or exc}", file=sys.stderr)
        return 1
    for f in faults:
        fleet.inject(**f)
    radio = None
    if rcfg is not None:
        from .radio import SwarmRadio

        radio = SwarmRadio(rcfg, fleet.true_positions, clock=lambda: fleet.sim_time)
        try:
            radio.start()
        except OSError as exc:
            fleet.stop()
            print(f"sitl_mock: error: radio: {exc.strerror or exc}", file=sys.stderr)
            return 1
        for f in rfaults:
            radio.inject(**f)
    names = ["quadrotor"] * cfg.n_quads + ["rover"] * cfg.n_rovers
    for i in range(cfg.n):
        e, nn, u = fleet.spawn[i, 1], fleet.spawn[i, 0], -fleet.spawn[i, 2]
        print(f"vehicle {i}: sysid {cfg.sysid(i)} {names[i]:9s} api udp {cfg.local_base_port + i} -> "
              f"127.0.0.1:{cfg.api_port(i)} (MAVSDK udpin://0.0.0.0:{cfg.api_port(i)})  "
              f"gcs udp {cfg.gcs_local_base_port + i} -> 127.0.0.1:{cfg.gcs_port}  "
              f"spawn ENU ({e:.1f}, {nn:.1f}, {u:.1f})", flush=True)
    if radio is not None:
        rng = "unlimited" if rcfg.range_m is None else f"{rcfg.range_m:g} m"
        print(f"radio: vehicle i's modem on udp {rcfg.bind_host}:{rcfg.base_port}+i, range {rng}, latency "
              f"{rcfg.latency_ms:g}+-{rcfg.jitter_ms:g} ms, loss {rcfg.loss:g}"
              + (f", monitor udp {rcfg.monitor_port}" if rcfg.monitor_port is not None else ""), flush=True)
    if cfg.signing_key is not None:
        print("signing: on (unsigned commands and setpoints are ignored)", flush=True)
    tty = sys.stdout.isatty()
    stop = {"flag": False}

    def _sig(signum, frame):
        stop["flag"] = True

    signal.signal(signal.SIGINT, _sig)
    signal.signal(signal.SIGTERM, _sig)
    t_end = None if args.duration is None else time.monotonic() + args.duration
    last_plain = 0.0
    code = 0
    try:
        while not stop["flag"]:
            if t_end is not None and time.monotonic() >= t_end:
                break
            if not fleet.running:
                print(f"\nsitl_mock: error: loop stopped: {fleet.error!r}", file=sys.stderr)
                code = 1
                break
            now = time.monotonic()
            if tty:
                sys.stdout.write("\r" + _status(fleet) + "\x1b[K")
                sys.stdout.flush()
            elif now - last_plain >= 5.0:
                print(_status(fleet), flush=True)
                last_plain = now
            time.sleep(0.25)
    finally:
        if radio is not None:
            radio.stop()
        fleet.stop()
    if tty:
        sys.stdout.write("\n")
    print("stopped: " + _status(fleet), flush=True)
    return code


if __name__ == "__main__":
    sys.exit(main())
