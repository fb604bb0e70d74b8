"""``fleetctl run``: a flight as a sequence of phases, one module each.

- :mod:`~fleetctl.runtime.flight`: :func:`~fleetctl.runtime.flight.run_mission`, the sequence
  open -> preflight -> take-off -> form-up -> outer loop -> end, with the safety handling.
- :mod:`~fleetctl.runtime.options`: RunOptions, RunResult, EXIT_CODES.
- :mod:`~fleetctl.runtime.context`: the frozen flight context every phase takes, the event
  log, signals, waiting on the run clock.
- :mod:`~fleetctl.runtime.session`: opening/closing the mock, clock, writers and links.
- :mod:`~fleetctl.runtime.preflight`: discovery, kinds, origins, health, theorem checks.
- :mod:`~fleetctl.runtime.plans`: pure planners (take-off layers, rover form-up check, landing
  spots); :mod:`~fleetctl.runtime.takeoff`, :mod:`~fleetctl.runtime.formup` (and its
  position-setpoint executor), :mod:`~fleetctl.runtime.landing`.
- :mod:`~fleetctl.runtime.loop`: the outer loop's tick; :mod:`~fleetctl.runtime.law` (the law
  stage), :mod:`~fleetctl.runtime.states` (state source, filter, setpoint sink),
  :mod:`~fleetctl.runtime.shaping` (setpoint shaping), :mod:`~fleetctl.runtime.monitors`,
  :mod:`~fleetctl.runtime.stats`, :mod:`~fleetctl.runtime.observers` (record, live view).
- :mod:`~fleetctl.runtime.summary`: summary.json from the phases' results.
- :mod:`~fleetctl.runtime.safety` (geofence, watchdog, lost vehicles),
  :mod:`~fleetctl.runtime.clock`, :mod:`~fleetctl.runtime.live`, :mod:`~fleetctl.runtime.mockproc`.
"""
