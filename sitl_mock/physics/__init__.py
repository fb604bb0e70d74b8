"""sitl_mock.physics: vectorised vehicle models for the PX4 stand-in (no I/O, no clocks).

```python
from sitl_mock.physics import QuadParams, QuadBank, RoverParams, RoverBank, Setpoints
bank = QuadBank(n=200, params=QuadParams(), spawn_ned=np.zeros((200, 3)), seed=0)
sp = Setpoints.empty(200)            # NaN = unset per axis (PX4 trajectory_setpoint semantics)
bank.armed[:] = True
sp.pos[:] = (0, 0, -2.5)             # NED: 2.5 m above the spawn
for _ in range(250): bank.step(1 / 250, sp)
```

- :mod:`.quad`: quadrotor rigid body (thesis 2.18) with PX4's position/velocity cascade and the
  attitude loop (2.23); :mod:`.rover`: differential drive (2.10) with POI linearisation
  (2.13)-(2.17); :mod:`.disturbances`: wind with gusts, telemetry noise;
  :mod:`.estimator`: PX4 EKF2's estimate error (profiles tuned / px4-default / ideal), which
  the quadrotor cascade acts on (``QuadBank(..., estimator="tuned")``);
  :mod:`.fidelity`: flies the PX4 SIH reference manoeuvres on K seeded vehicles.
"""

from .disturbances import TelemetryNoise, Wind
from .estimator import PROFILES, EstimatorBank, EstimatorProfile
from .params import ParamError, QuadParams, RoverParams
from .quad import PHYSICS_HZ, G, QuadBank
from .rover import RoverBank
from .setpoints import Setpoints

__all__ = ["QuadParams", "QuadBank", "RoverParams", "RoverBank", "Setpoints", "Wind",
           "TelemetryNoise", "ParamError", "G", "PHYSICS_HZ", "EstimatorBank", "EstimatorProfile",
           "PROFILES"]
