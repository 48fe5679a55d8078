"""A training run's per-update log, `metrics.csv`: its one writer and its one reader.

One row per update, the columns fixed by the first row written (`update`, `env_steps`,
then the trainer's metrics); a resumed run appends to the file after dropping the rows
logged past its checkpoint (`truncate`). Every reader of the file (`uav-iscc curves`, the
plots, the reproduction's curves, the writer on resume) calls `read`.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path
from typing import Any

FILE = "metrics.csv"


def read(path: Path) -> list[dict[str, str]]:
    """The rows of a run's metrics.csv (one per update), as strings keyed by column."""
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def start(path: Path, fields: list[str], rows: Sequence[dict[str, Any]] = ()) -> None:
    """A new log at `path` (replacing any file there): the header `fields`, then `rows`."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(fields)
        w.writerows([r.get(k, "") for k in fields] for r in rows)


def append(path: Path, fields: list[str], row: dict[str, Any]) -> None:
    """Append `row`'s values of `fields` ("" where it has none) to the log at `path`."""
    with open(path, "a", newline="") as fh:
        csv.writer(fh).writerow([row.get(k, "") for k in fields])


def truncate(path: Path, max_update: int) -> None:
    """Drop the rows logged after update `max_update` (an interrupted run may have logged
    past its checkpoint)."""
    if not Path(path).exists():
        return
    rows = read(path)
    if not rows:
        return
    start(path, list(rows[0]), [r for r in rows if int(float(r["update"])) <= max_update])
