"""Flight logs: writers used by ``fleetctl run`` (:mod:`~fleetctl.logs.tlog`,
:mod:`~fleetctl.logs.record`) and ``fleetctl replay``'s readers and analysis.

Replay modules: :mod:`~fleetctl.logs.tlog_reader` (streaming CRC-checked tlog reader),
:mod:`~fleetctl.logs.tlog_source` (tlog -> mission-frame telemetry, origins),
:mod:`~fleetctl.logs.ulog` (PX4 ULog via pyulog), :mod:`~fleetctl.logs.record_reader`
(``record.jsonl``), :mod:`~fleetctl.logs.telemetry` (the normalised form),
:mod:`~fleetctl.logs.accumulate` (bounded-memory statistics and fleet metrics),
:mod:`~fleetctl.logs.replay` (the ``replay`` entry point), :mod:`~fleetctl.logs.figures`,
:mod:`~fleetctl.logs.reevaluate`, :mod:`~fleetctl.logs.stream`, :mod:`~fleetctl.logs.synth`
(synthetic logs for tests and benchmarks). See docs/replay.md.
"""
