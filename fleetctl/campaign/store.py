"""Crash-safe columnar results: one Parquet part file per batch of trials, written atomically.

A campaign directory holds ``campaign.json`` (the manifest: mission, grid, trials, seed) and
``results/part-NNNNNN.parquet`` files, each one batch of finished trial rows (one Dask task's).
A part is written to a temporary name and renamed, so a crash or kill never leaves a
half-written part: at most the batches still running are lost, and ``--resume`` recomputes
exactly those trials (trial seeds do not depend on the order of execution).
``results.parquet`` is the consolidated, trial-sorted table written when a campaign finishes.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

MANIFEST = "campaign.json"
PARTS = "results"
FINAL = "results.parquet"


def _part_number(path: Path) -> int:
    return int(path.stem.split("-")[1])


class ResultStore:
    """Append-only store of trial rows in ``root``. Opening creates nothing; ``write_manifest``
    and ``append`` create files."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self._next: int | None = None

    @property
    def parts_dir(self) -> Path:
        return self.root / PARTS

    def exists(self) -> bool:
        return (self.root / MANIFEST).is_file()

    def write_manifest(self, manifest: dict) -> None:
        self.root.mkdir(parents=True, exist_ok=True)
        tmp = self.root / (MANIFEST + ".tmp")
        tmp.write_text(json.dumps(manifest, indent=2, sort_keys=True))
        os.replace(tmp, self.root / MANIFEST)

    def read_manifest(self) -> dict:
        return json.loads((self.root / MANIFEST).read_text())

    def _next_part(self) -> Path:
        """The next part's path: after the highest part on disk (listed once per store object,
        then counted, so a campaign of many batches does not list the directory per batch)."""
        if self._next is None:
            self.parts_dir.mkdir(parents=True, exist_ok=True)
            self._next = max((_part_number(q) for q in self.parts_dir.glob("part-*.parquet")), default=-1) + 1
        k = self._next
        self._next += 1
        return self.parts_dir / f"part-{k:06d}.parquet"

    def append(self, rows: list[dict]) -> None:
        """Write ``rows`` as a new part, atomically (fsync'ed before the rename)."""
        if not rows:
            return
        table = pa.Table.from_pylist(rows)
        path = self._next_part()
        tmp = path.with_suffix(".parquet.tmp")
        with open(tmp, "wb") as fh:
            pq.write_table(table, fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)

    def _parts(self) -> list[Path]:
        if not self.parts_dir.is_dir():
            return []
        return sorted(self.parts_dir.glob("part-*.parquet"), key=_part_number)

    def read(self) -> pa.Table | None:
        """All rows written so far (duplicates of a trial, possible after a crash between a
        flush and its bookkeeping, are dropped keeping the first), sorted by trial."""
        parts = self._parts()
        if not parts:
            return None
        tables = [pq.read_table(p) for p in parts]
        table = pa.concat_tables(tables, promote_options="permissive")
        trials = table.column("trial").to_pylist()
        seen: set[int] = set()
        keep = []
        for k, t in enumerate(trials):
            if t not in seen:
                seen.add(t)
                keep.append(k)
        table = table.take(pa.array(keep))
        return table.sort_by("trial")

    def finished_trials(self) -> set[int]:
        """The trials with a row on disk (reads only the ``trial`` column of every part)."""
        parts = self._parts()
        if not parts:
            return set()
        import pyarrow.dataset as ds

        col = ds.dataset([str(p) for p in parts], format="parquet").to_table(columns=["trial"]).column("trial")
        return set(col.to_pylist())

    def consolidate(self) -> Path:
        """Write ``results.parquet`` (all rows, sorted by trial) atomically and return its path."""
        table = self.read()
        path = self.root / FINAL
        tmp = path.with_suffix(".parquet.tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, path)
        return path
