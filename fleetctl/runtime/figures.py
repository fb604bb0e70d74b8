"""The figures at the end of ``fleetctl run --out DIR`` (``--no-figures`` skips them).

After the flight (never on the loop's path): :func:`fleetctl.logs.run_figures.write_run_figures`
on the run's own ``record.jsonl`` and the ideal run ``summary.compare_ideal`` already computed
(not simulated again). A failure is an event (``figures failed``) and changes nothing else: the
exit code is the flight's. The time it took is in the event and in ``summary.json``
(``figures.wall_s``).
"""

from __future__ import annotations

import time
from pathlib import Path


def flight_figures(mission, out: Path, rec, log, *, ideal_result=None, ideal: dict | None = None,
                   min_physical: float | None = None) -> dict:
    """Draw the flight's figures into ``out``; returns ``{"files", "wall_s"}`` or
    ``{"error", "wall_s"}`` (also logged as an event)."""
    w0 = time.perf_counter()
    try:
        if rec is not None:
            rec.flush()
        from fleetctl.logs.run_figures import write_run_figures

        files = write_run_figures(Path(out) / "record.jsonl", out, mission, ideal_result=ideal_result, ideal=ideal,
                                  min_physical=min_physical)
        wall = round(time.perf_counter() - w0, 3)
        log.event("figures written", detail={"files": files, "wall_s": wall})
        return {"files": files, "wall_s": wall}
    except Exception as e:  # the figures never change how the run ended
        wall = round(time.perf_counter() - w0, 3)
        err = f"{type(e).__name__}: {e}"
        log.event("figures failed", detail=f"{err} (the run's exit code is unchanged)")
        return {"error": err, "wall_s": wall}
