"""MAVSDK (the real client library, native core) flies every vehicle of a multi-vehicle mock.

Connects one Mavsdk instance per vehicle to its API port (``udpin://127.0.0.1:<api_port(i)>``,
like ``udpin://0.0.0.0:14540`` on PX4 SITL), arms, takes off, starts Offboard, flies a velocity
NED and an acceleration NED setpoint, checks the telemetry MAVSDK decoded shows the commanded
motion, lands and disarms. Mock at --speed 1 (MAVSDK's timeouts are wall time).
"""

import asyncio
import math
import time

import pytest

import mavsdk  # noqa: F401  a declared test dependency: a missing install must fail, not skip
from mavsdk import ComponentType, Configuration  # noqa: E402
from mavsdk.asyncio import Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import OffboardAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402
from mavsdk.plugins.offboard import AccelerationNed, VelocityNedYaw  # noqa: E402

from sitl_mock import MockConfig, MockFleet  # noqa: E402

N = 3


async def _wait(pred, timeout, what):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if await pred():
            return
        await asyncio.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


async def _fly(i: int, port: int, fleet: MockFleet, results: dict):
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as m:
        await m.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await m.first_autopilot(timeout_s=15)
        assert system is not None, f"vehicle {i}: MAVSDK found no autopilot"
        action, off, tel = ActionAsync(system), OffboardAsync(system), TelemetryAsync(system)

        async def pv():
            return await tel.position_velocity_ned()

        async def healthy():
            h = await tel.health()
            return (h.is_home_position_ok and h.is_armable and h.is_global_position_ok
                    and h.is_local_position_ok and h.is_gyrometer_calibration_ok
                    and h.is_accelerometer_calibration_ok and h.is_magnetometer_calibration_ok)

        # what MAVSDK's examples wait for before arming on PX4
        await _wait(healthy, 15, f"vehicle {i}: health all ok")

        await action.arm()
        await action.takeoff()

        async def climbed():
            return (await pv()).position.down_m < -2.0 and await tel.in_air()

        await _wait(climbed, 20, f"vehicle {i}: takeoff to 2 m")

        # velocity NED setpoint: 1 m/s north
        await off.set_velocity_ned(VelocityNedYaw(1.0, 0.0, 0.0, 0.0))
        await off.start()
        assert await off.is_active()
        start = (await pv()).position.north_m
        await asyncio.sleep(4.0)
        s = await pv()
        results[(i, "vel_north")] = s.velocity.north_m_s
        results[(i, "moved_north")] = s.position.north_m - start
        assert fleet.truth(i)["mode"] == "OFFBOARD"

        # acceleration NED setpoint: -0.8 m/s^2 north (brake and reverse)
        await off.set_acceleration_ned(AccelerationNed(-0.8, 0.0, 0.0))
        v0 = (await pv()).velocity.north_m_s
        await asyncio.sleep(2.5)
        v1 = (await pv()).velocity.north_m_s
        results[(i, "dv_north")] = v1 - v0

        await off.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        await asyncio.sleep(0.5)
        await off.stop()
        await action.land()

        async def landed():
            return not await tel.in_air()

        await _wait(landed, 25, f"vehicle {i}: landing")

        async def disarmed():
            return not await tel.armed()

        try:
            await action.disarm()  # may already be auto-disarmed, as PX4 does after landing
        except Exception:
            pass
        await _wait(disarmed, 10, f"vehicle {i}: disarm")
        results[(i, "done")] = True


@pytest.mark.timeout(150)
def test_mavsdk_flies_every_vehicle_of_a_multi_vehicle_mock():
    cfg = MockConfig(estimator="ideal", n_quads=N, spawn_enu=[(0, 0, 0), (3, 0, 0), (0, 3, 0)], speed=1.0).with_free_ports()
    results: dict = {}
    with MockFleet(cfg) as fleet:
        async def main():
            await asyncio.gather(*[_fly(i, cfg.api_port(i), fleet, results) for i in range(N)])

        asyncio.run(main())
        assert fleet.error is None
        for i in range(N):
            assert results[(i, "done")]
            assert 0.7 < results[(i, "vel_north")] < 1.3, results
            assert results[(i, "moved_north")] > 2.0, results
            # 2.5 s at -0.8 m/s^2 -> about -2 m/s change (with the inner loop's lag)
            assert results[(i, "dv_north")] < -1.2, results
            truth = fleet.truth(i)
            assert not truth["armed"] and truth["landed"]
            assert math.isfinite(truth["position_ned"][0])
