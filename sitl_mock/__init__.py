"""sitl_mock: a PX4-faithful, multi-vehicle SITL stand-in speaking real MAVLink 2 over UDP.

```python
from sitl_mock import MockConfig, MockFleet
with MockFleet(MockConfig(n_quads=3).with_free_ports()) as fleet:
    ...   # talk MAVLink to 127.0.0.1:fleet.cfg.local_base_port + i, or listen on api_port(i)
```
Layout: ``physics/`` (vehicle models), ``autopilot/`` (PX4 commander: modes, offboard rules,
failsafes, parameters), ``endpoint/`` (UDP links, telemetry streams, fast MAVLink packer,
signing, fault injection), ``fleet.py`` (config + the single loop thread), ``__main__`` (CLI).
Never imports fleetctl.
"""

from .fleet import ConfigError, MockConfig, MockFleet, load_signing_key

__all__ = ["MockConfig", "MockFleet", "ConfigError", "load_signing_key"]
