"""Turn a PX4 parameter capture (dump_params.py) into the table the mock ships.

    python benchmarks/px4/build_param_data.py CAPTURE.json PARAMETERS.json.xz OUT.json.xz \
        --airframe-name sihsim_quadx [--romfs ETC_DIR]

CAPTURE.json is what ``dump_params.py --metadata`` wrote from a freshly booted PX4 SITL (the
listed parameters in PX4's index order plus the compiled-in ones PX4 answers only by name);
PARAMETERS.json.xz is PX4's published metadata of the same build (``etc/extras``), from which
each row gets its firmware default, range, unit, description and volatile flag. Cross-checks,
each fatal: every captured name is in the metadata with the same type (INT32 <-> Int32, REAL32
<-> Float), names are sorted as PX4 sorts them (strcmp), listed indices are 0..count-1, the
_HASH_CHECK PX4 sent equals PX4's CRC32 recomputed from the captured values. With ``--romfs``
it reports, for every listed value that differs from the firmware default, the startup file
line that set it (rcS, rc.*_defaults, the airframe), or that PX4 learned it at run time.
"""

from __future__ import annotations

import argparse
import json
import lzma
import os
import re
import struct
import sys
import zlib

_TYPES = {"Int32": 6, "Float": 9}


def crc32part(data: bytes, crc: int) -> int:
    """PX4's crc32part (reflected CRC-32 table, no pre/post inversion) via zlib."""
    return (zlib.crc32(data, crc ^ 0xFFFFFFFF) ^ 0xFFFFFFFF) & 0xFFFFFFFF


def wire_of(ptype: int, value) -> int:
    if ptype == 6:
        return struct.unpack("<I", struct.pack("<i", int(value)))[0]
    return struct.unpack("<I", struct.pack("<f", float(value)))[0]


#: values PX4 itself writes at run time (no startup line sets them)
_RUNTIME = {
    "CAL_BARO0_ID": "assigned by PX4's sensor calibration when the simulated barometer registers",
    "CAL_BARO0_PRIO": "assigned by PX4's sensor calibration when the simulated barometer registers",
    "MAV_SYS_ID": "rcS: param set MAV_SYS_ID $((px4_instance+1))",
}


def romfs_files(romfs: str, airframe_file: str) -> list[str]:
    """The startup files PX4 runs for this airframe: rcS, the simulator scripts, the airframe and
    what it sources (rc.*_defaults), rc.vehicle_setup and the vehicle type's rc.*_apps."""
    posix, common = os.path.join(romfs, "init.d-posix"), os.path.join(romfs, "init.d")
    files = [os.path.join(posix, f) for f in ("rcS", "px4-rc.simulator", "px4-rc.sihsim", "px4-rc.mavlink")]
    todo = [os.path.join(posix, "airframes", airframe_file)]
    vehicle_type = None
    while todo:
        f = todo.pop(0)
        files.append(f)
        with open(f) as fh:
            for line in fh:
                m = re.match(r"^\s*\.\s+\$\{R\}etc/init\.d/(rc\.[A-Za-z0-9_]+)", line)
                if m:
                    todo.append(os.path.join(common, m.group(1)))
                m = re.match(r"^\s*set\s+VEHICLE_TYPE\s+(\S+)", line)
                if m:
                    vehicle_type = m.group(1)
    files.append(os.path.join(common, "rc.vehicle_setup"))
    if vehicle_type:
        files.append(os.path.join(common, f"rc.{vehicle_type}_apps"))
    return [f for f in files if os.path.exists(f)]


def romfs_sources(romfs: str, airframe_file: str) -> dict[str, list[str]]:
    """NAME -> ['file:line: text'] for every `param set[-default] NAME` in those startup files."""
    pat = re.compile(r"^\s*param\s+(set-default|set)\s+(?:-s\s+)?([A-Z0-9_]+)\s+(\S+)")
    out: dict[str, list[str]] = {}
    for f in romfs_files(romfs, airframe_file):
        with open(f) as fh:
            for k, line in enumerate(fh, 1):
                m = pat.match(line)
                if m:
                    out.setdefault(m.group(2), []).append(
                        f"{os.path.relpath(f, romfs)}:{k}: {' '.join(line.split('#')[0].split())}")
    return out


def build(capture: dict, meta: dict, airframe_name: str, romfs: str | None) -> tuple[dict, list[str]]:
    md = {p["name"]: p for p in meta["parameters"]}
    listed = capture["params"]
    count = capture["param_count"]
    if not capture["complete"] or len(listed) != count:
        raise SystemExit("capture is incomplete")
    if [p["index"] for p in listed] != list(range(count)):
        raise SystemExit("listed indices are not 0..count-1")
    rows = [(p, True) for p in listed] + [(p, False) for p in capture["unlisted"]]
    rows.sort(key=lambda r: r[0]["name"].encode())
    names = [r[0]["name"] for r in rows]
    if len(set(names)) != len(names):
        raise SystemExit("duplicate names")
    used = [r[0]["name"] for r in rows if r[1]]
    if used != [p["name"] for p in listed]:
        raise SystemExit("PX4's index order is not strcmp order of the names")
    table, notes = [], []
    h = 0
    for p, is_listed in rows:
        m = md.get(p["name"])
        if m is None:
            raise SystemExit(f"{p['name']}: not in PX4's metadata")
        if _TYPES[m["type"]] != p["type"]:
            raise SystemExit(f"{p['name']}: captured type {p['type']} but metadata says {m['type']}")
        if not is_listed and p["index"] != 65535:
            raise SystemExit(f"{p['name']}: unlisted but index {p['index']}")
        wire = int(p["wire_hex"][6:8] + p["wire_hex"][4:6] + p["wire_hex"][2:4] + p["wire_hex"][0:2], 16)
        if is_listed and not m.get("volatile"):
            h = crc32part(p["name"].encode(), h)
            h = crc32part(struct.pack("<I", wire), h)
        table.append([p["name"], p["type"], wire, 1 if is_listed else 0, wire_of(p["type"], m["default"]),
                      m.get("min"), m.get("max"), m.get("units", ""), 1 if m.get("volatile") else 0,
                      m.get("shortDesc", "")])
    hc = capture["hash_check"]
    if hc is None or hc["value"] != h:
        raise SystemExit(f"_HASH_CHECK {hc and hc['value']} != recomputed {h}")
    if romfs:
        af = capture["airframe"]
        af_file = next(f for f in os.listdir(os.path.join(romfs, "init.d-posix", "airframes"))
                       if f.startswith(f"{af}_") and "." not in f)
        src = romfs_sources(romfs, af_file)
        for r in table:
            if r[3] and r[2] != r[4]:
                name = r[0]
                where = src.get(name)
                if name in _RUNTIME:
                    why = _RUNTIME[name]
                elif where:
                    why = "; ".join(where)
                elif r[8]:
                    why = "volatile: learned by PX4 at run time"
                else:
                    why = "UNEXPLAINED"
                notes.append(f"{name}: firmware default {_val(r[1], r[4])} -> {_val(r[1], r[2])} ({why})")
    data = {
        "format": 1,
        "source": ("PX4 SITL (PX4-Autopilot a70a5583931d, px4_sitl_default), parameters downloaded over "
                   "MAVLink at boot (benchmarks/px4/dump_params.py) and merged with PX4's parameters.json "
                   "(benchmarks/px4/build_param_data.py); PX4 is BSD-3-Clause, see LICENSE.PX4"),
        "captured_utc": capture["captured_utc"],
        "airframe": capture["airframe"],
        "airframe_name": airframe_name,
        "mav_type": capture["heartbeat"]["type"],
        "captured_sysid": capture["sysid"],
        "param_count": count,
        "hash_check": h,
        "flight_sw_version": capture["flight_sw_version"],
        "capabilities": capture["capabilities"],
        "columns": ["name", "type", "value_bits", "listed", "firmware_default_bits", "min", "max",
                    "units", "volatile", "short_desc"],
        "params": table,
    }
    return data, notes


def _val(ptype: int, bits: int):
    raw = struct.pack("<I", bits)
    return struct.unpack("<i", raw)[0] if ptype == 6 else round(struct.unpack("<f", raw)[0], 7)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("capture")
    ap.add_argument("metadata")
    ap.add_argument("out")
    ap.add_argument("--airframe-name", required=True)
    ap.add_argument("--romfs", default=None, help="PX4's etc/ directory, to explain non-default values")
    a = ap.parse_args(argv)
    with open(a.capture) as fh:
        capture = json.load(fh)
    with lzma.open(a.metadata, "rt") if a.metadata.endswith(".xz") else open(a.metadata) as fh:
        meta = json.load(fh)
    data, notes = build(capture, meta, a.airframe_name, a.romfs)
    text = json.dumps(data, separators=(",", ":"))
    with lzma.open(a.out, "wt", preset=9) as fh:
        fh.write(text)
    listed = sum(r[3] for r in data["params"])
    print(f"{a.out}: airframe {data['airframe']} {a.airframe_name}: {listed} listed + "
          f"{len(data['params']) - listed} by name only, hash {data['hash_check']} (matches PX4's)")
    for n in notes:
        print("  " + n)
    return 1 if any("UNEXPLAINED" in n for n in notes) else 0


if __name__ == "__main__":
    sys.exit(main())
