"""PX4 facts the mock honours: mode encoding, HEARTBEAT flags, SYS_STATUS bits, live parameters.

Sources (see ``../shared/design/PX4_PROTOCOL.md``): PX4 ``px4_custom_mode.h``,
``streams/HEARTBEAT.hpp``, ``commander``; MAVSDK ``telemetry_impl.cpp`` (which SYS_STATUS bits it
reads for health).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# --- our flight modes (index into MODES) -------------------------------------------------------
HOLD, TAKEOFF, LAND, RTL, OFFBOARD, POSCTL = 0, 1, 2, 3, 4, 5
MODE_NAMES = ("HOLD", "TAKEOFF", "LAND", "RTL", "OFFBOARD", "POSCTL")

# PX4 main modes / AUTO sub modes (px4_custom_mode.h)
MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = 1, 2, 3, 4, 5, 6, 7
SUB_READY, SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND = 1, 2, 3, 4, 5, 6

#: (main, sub) for each of our modes
PX4_MODE = {
    HOLD: (MAIN_AUTO, SUB_LOITER),
    TAKEOFF: (MAIN_AUTO, SUB_TAKEOFF),
    LAND: (MAIN_AUTO, SUB_LAND),
    RTL: (MAIN_AUTO, SUB_RTL),
    OFFBOARD: (MAIN_OFFBOARD, 0),
    # Position mode: only as PX4's offboard-loss failsafe enters it (COM_OBL_RC_ACT 0; PX4 SIH,
    # no sticks: it holds position). Not selectable by command (no manual control here)
    POSCTL: (MAIN_POSCTL, 0),
}
FROM_PX4 = {v: k for k, v in PX4_MODE.items() if k != POSCTL}


def custom_mode(mode: int) -> int:
    """PX4 custom_mode word: main mode in bits 16-23, sub mode in bits 24-31."""
    main, sub = PX4_MODE[mode]
    return (main << 16) | (sub << 24)


def decode_custom_mode(word: int) -> tuple[int, int]:
    """(main, sub) from a PX4 custom_mode word."""
    return (word >> 16) & 0xFF, (word >> 24) & 0xFF


# HEARTBEAT base_mode flags
MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MODE_FLAG_GUIDED = 8
MODE_FLAG_AUTO = 4
MODE_FLAG_STABILIZE = 16
MODE_FLAG_MANUAL_INPUT_ENABLED = 64
MODE_FLAG_SAFETY_ARMED = 128


def base_mode(mode: int, armed: bool) -> int:
    """HEARTBEAT base_mode as PX4 encodes it (custom mode enabled, stabilised, auto|guided)."""
    b = MODE_FLAG_CUSTOM_MODE_ENABLED | MODE_FLAG_STABILIZE
    if mode in (HOLD, TAKEOFF, LAND, RTL, OFFBOARD):
        b |= MODE_FLAG_AUTO | MODE_FLAG_GUIDED
    elif mode == POSCTL:
        b |= MODE_FLAG_MANUAL_INPUT_ENABLED   # PX4 SIH in its failsafe POSCTL: base_mode 209 armed
    if armed:
        b |= MODE_FLAG_SAFETY_ARMED
    return b


# system_status
MAV_STATE_STANDBY, MAV_STATE_ACTIVE, MAV_STATE_CRITICAL = 3, 4, 5
MAV_TYPE_QUADROTOR, MAV_TYPE_GROUND_ROVER = 2, 10
MAV_AUTOPILOT_PX4 = 12

# landed state (EXTENDED_SYS_STATE)
LANDED_UNDEFINED, LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = 0, 1, 2, 3, 4

# SYS_STATUS sensor bits MAVSDK reads (telemetry_impl.cpp process_sys_status)
SENSOR_3D_GYRO = 1
SENSOR_3D_ACCEL = 2
SENSOR_3D_MAG = 4
SENSOR_ABS_PRESSURE = 8
SENSOR_GPS = 32
SENSOR_ANGULAR_RATE_CONTROL = 1024
SENSOR_ATTITUDE_STABILIZATION = 2048
SENSOR_YAW_POSITION = 4096
SENSOR_Z_ALTITUDE_CONTROL = 8192
SENSOR_XY_POSITION_CONTROL = 16384
SENSOR_MOTOR_OUTPUTS = 32768
SENSOR_AHRS = 2097152
SENSOR_BATTERY = 33554432
SENSOR_PREARM_CHECK = 268435456
SENSORS_ALL = (SENSOR_3D_GYRO | SENSOR_3D_ACCEL | SENSOR_3D_MAG | SENSOR_ABS_PRESSURE | SENSOR_GPS
               | SENSOR_ANGULAR_RATE_CONTROL | SENSOR_ATTITUDE_STABILIZATION | SENSOR_YAW_POSITION
               | SENSOR_Z_ALTITUDE_CONTROL | SENSOR_XY_POSITION_CONTROL | SENSOR_MOTOR_OUTPUTS
               | SENSOR_AHRS | SENSOR_BATTERY | SENSOR_PREARM_CHECK)

# AUTOPILOT_VERSION capabilities the mock really implements
CAP_PARAM_FLOAT = 2
CAP_COMMAND_INT = 8
CAP_PARAM_ENCODE_BYTEWISE = 16
CAP_SET_POSITION_TARGET_LOCAL_NED = 128
CAP_SET_POSITION_TARGET_GLOBAL_INT = 256
CAP_MAVLINK2 = 8192
CAPABILITIES = (CAP_PARAM_FLOAT | CAP_COMMAND_INT | CAP_PARAM_ENCODE_BYTEWISE
                | CAP_SET_POSITION_TARGET_LOCAL_NED | CAP_SET_POSITION_TARGET_GLOBAL_INT | CAP_MAVLINK2)
#: PX4 v1.15.0 release, as flight_sw_version encodes it (major<<24 | minor<<16 | patch<<8 | type 255)
FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255

# COMMAND_ACK results
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED, IN_PROGRESS = 0, 1, 2, 3, 4, 5

# MAV_CMD ids
CMD_NAV_RETURN_TO_LAUNCH = 20
CMD_NAV_LAND = 21
CMD_NAV_TAKEOFF = 22
CMD_DO_SET_MODE = 176
CMD_DO_REPOSITION = 192
CMD_COMPONENT_ARM_DISARM = 400
CMD_GET_MESSAGE_INTERVAL = 510
CMD_SET_MESSAGE_INTERVAL = 511
CMD_REQUEST_MESSAGE = 512
CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520
ARM_FORCE_MAGIC = 21196

# COM_OBL_RC_ACT -> our action
OBL_ACTION = {0: POSCTL, 1: HOLD, 2: HOLD, 3: RTL, 4: LAND, 5: HOLD, 6: "disarm", 7: "disarm"}

PARAM_INT32, PARAM_REAL32 = 6, 9


@dataclass(frozen=True)
class ParamSpec:
    """A PX4 parameter the mock *models* (setting it changes behaviour): name, MAVLink type
    (6 INT32, 9 REAL32), unit, the range the mock accepts (values set over MAVLink are clamped
    into it, configuration outside it is refused), meaning. Values, defaults included, come from
    PX4's own table (``autopilot/params.py``); every other PX4 parameter is stored and echoed."""

    name: str
    type: int
    unit: str
    lo: float
    hi: float
    doc: str


#: The PX4 parameters the commander and the physics read (PX4 SITL's values at boot).
LIVE_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("COM_DISARM_LAND", PARAM_REAL32, "s", -1, 20, "auto-disarm delay after landing"),
    ParamSpec("COM_DISARM_PRFLT", PARAM_REAL32, "s", -1, 20, "auto-disarm if no takeoff after arming"),
    ParamSpec("COM_OBL_RC_ACT", PARAM_INT32, "", 0, 7, "offboard-loss action: 0 Position (holds), 1-2,5 Hold, 3 Return, 4 Land, 6-7 Disarm"),
    ParamSpec("COM_OF_LOSS_T", PARAM_REAL32, "s", 0, 60, "offboard setpoint timeout"),
    ParamSpec("MIS_TAKEOFF_ALT", PARAM_REAL32, "m", 0, 80, "takeoff altitude above home"),
    ParamSpec("MPC_ACC_HOR_MAX", PARAM_REAL32, "m/s^2", 2, 15, "horizontal acceleration setpoint limit"),
    ParamSpec("MPC_LAND_SPEED", PARAM_REAL32, "m/s", 0.3, 3, "landing descent speed"),
    ParamSpec("MPC_TILTMAX_AIR", PARAM_REAL32, "deg", 20, 89, "tilt limit in flight"),
    ParamSpec("MPC_TKO_SPEED", PARAM_REAL32, "m/s", 1, 5, "takeoff climb speed"),
    ParamSpec("MPC_XY_CRUISE", PARAM_REAL32, "m/s", 3, 20, "horizontal speed in Return"),
    ParamSpec("MPC_XY_VEL_MAX", PARAM_REAL32, "m/s", 0, 20, "horizontal speed limit"),
    ParamSpec("MPC_Z_VEL_MAX_DN", PARAM_REAL32, "m/s", 0.5, 4, "descent speed limit"),
    ParamSpec("MPC_Z_VEL_MAX_UP", PARAM_REAL32, "m/s", 0.5, 8, "climb speed limit"),
    ParamSpec("RTL_RETURN_ALT", PARAM_REAL32, "m", 0, 150, "Return altitude above home"),
)
LIVE = {p.name: p for p in LIVE_PARAMS}

#: parameters a fleet's configuration cannot set: the mock derives them (as PX4's rcS does)
DERIVED_PARAMS = {
    "MAV_SYS_ID": "each vehicle's system id (1 + index)",
    "SIH_LOC_LAT0": "the home (MockConfig.home / --home)",
    "SIH_LOC_LON0": "the home (MockConfig.home / --home)",
    "SIH_LOC_H0": "the home (MockConfig.home / --home)",
}

#: PX4 parameter -> (QuadParams field, scale from PX4 units to SI)
PHYSICS_PARAM = {
    "MPC_XY_VEL_MAX": ("xy_vel_max", 1.0),
    "MPC_Z_VEL_MAX_UP": ("z_vel_max_up", 1.0),
    "MPC_Z_VEL_MAX_DN": ("z_vel_max_dn", 1.0),
    "MPC_ACC_HOR_MAX": ("acc_hor_max", 1.0),
    "MPC_TILTMAX_AIR": ("tilt_max_rad", math.pi / 180.0),
}
