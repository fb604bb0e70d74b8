#!/usr/bin/env bash
# start_airframe.sh PX4_SITL_DIR AIRFRAME INSTANCE WORKDIR [SIMULATOR]
#
# Boots one headless PX4 SITL instance (the px4-sitl build's bin/ and etc/) with any airframe of
# its ROMFS (etc/init.d-posix/airframes/<AIRFRAME>_*), e.g. 10045 (sihsim_rover_ackermann), the
# way px4-sitl's own `start` boots 10040: instance i has MAV_SYS_ID i+1, offboard link local UDP
# 14580+i -> 14540+i, GCS link local 18570+i -> 14550. SIMULATOR (default sihsim) replaces the
# airframe's own simulator choice, so an airframe written for Gazebo boots on SIH (its parameter
# set is then the airframe's modules plus SIH's, not Gazebo's bridge). The pid goes to
# WORKDIR/pids, so px4-sitl's `stop WORKDIR` stops it. Used to capture the parameter sets shipped
# in sitl_mock/data (see benchmarks/px4/dump_params.py).
set -euo pipefail
SITL="${1:?usage: $0 PX4_SITL_DIR AIRFRAME INSTANCE WORKDIR [SIMULATOR]}"
AF="${2:?airframe id}"; I="${3:?instance}"; WORK="${4:?workdir}"; SIM="${5:-sihsim}"
SITL="$(cd "$SITL" && pwd)"
file="$(ls "$SITL/etc/init.d-posix/airframes" | grep -E "^${AF}_[^.]*$" | head -1)"
[ -n "$file" ] || { echo "no airframe ${AF} in $SITL/etc/init.d-posix/airframes" >&2; exit 2; }
for port in $((18570 + I)) $((14580 + I)) $((14280 + I)) $((13030 + I)) $((19450 + I)); do
	if ss -Hulan | awk '{print $4}' | sed 's/.*://' | grep -qx "$port"; then
		echo "UDP port $port already bound -- not starting" >&2; exit 1
	fi
done
mkdir -p "$WORK/bin"; WORK="$(cd "$WORK" && pwd)"
ln -sf "$SITL/bin/px4" "$WORK/bin/px4"
cp -f "$SITL/bin/px4-alias.sh" "$WORK/bin/px4-alias.sh"
while read -r m; do
	case "$m" in px4-*.sh|"") ;; *) ln -sf px4 "$WORK/bin/$m" ;; esac
done < "$SITL/modules.txt"
d="$WORK/$I"; rm -rf "$d"; mkdir -p "$d"
export PX4_SYS_AUTOSTART="$AF" PX4_SIMULATOR="$SIM" PX4_SIM_MODEL="${file#*_}"
( cd "$d" && exec "$WORK/bin/px4" -d "$SITL/etc" -i "$I" -w "$d" </dev/null >"$d/out.log" 2>&1 ) &
echo $! >> "$WORK/pids"
echo "started airframe $file as instance $I: pid $! (log $d/out.log)"
