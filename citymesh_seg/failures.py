"""A run's failures beside its output: ``OUT.errors.csv`` (a GeoPackage has an ``errors`` layer instead)."""

from __future__ import annotations

import os

#: columns of ``OUT.errors.csv``
ERROR_COLUMNS = ("file", "building_id", "stage", "message")


def errors_path(out) -> str:
    return f"{out}.errors.csv"


def write_errors(out, failures) -> str | None:
    """Write the run's failures to ``OUT.errors.csv`` (columns ``ERROR_COLUMNS``,
    atomic like every output) and return its path; with no failures, remove such a
    file left by an earlier run (it would describe another run) and return None."""
    import csv

    from .io.atomic import atomic_output

    path = errors_path(out)
    if not failures:
        if os.path.isfile(path):
            with open(path, newline="", encoding="utf-8") as f:
                ours = next(csv.reader(f), None) == list(ERROR_COLUMNS)
            if ours:
                os.remove(path)
        return None
    with atomic_output(path) as tmp:
        with open(tmp, "w", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            w.writerow(ERROR_COLUMNS)
            w.writerows((x.file, x.building_id or "", x.stage, x.message) for x in failures)
    return path
