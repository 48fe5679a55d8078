"""One source of verdicts: docs/reproduction.md's verdict table is generated from the
stored reports' check tables (`report.write_report`), never written by hand.

The doc holds the table between two markers; the first names the reports it is made of:

    <!-- verdicts: docs/figures/quick/report.md docs/figures/paper/report.md -->
    ...generated...
    <!-- verdicts: end -->

`python -m uav_iscc.experiments.verdicts docs/reproduction.md` rewrites the block from
those reports (paths relative to the working directory, the repository root);
tests/test_verdicts.py fails when the block and the reports disagree.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

BEGIN = re.compile(r"^<!-- verdicts: (?P<sources>.+?) -->$", re.M)
END = "<!-- verdicts: end -->"
_HEAD = "| figure | check | holds | evidence |"


def checks_of(report: str) -> list[list[str]]:
    """The rows (figure, check, holds, evidence) of a report.md's check table."""
    lines = report.splitlines()
    if _HEAD not in lines:
        raise ValueError(f"no check table ({_HEAD!r}) in the report")
    rows = []
    for line in lines[lines.index(_HEAD) + 2 :]:
        if not line.startswith("| "):
            break
        rows.append([c.strip() for c in line.strip()[2:-2].split(" | ", 3)])
    return rows


def _run(report: str) -> str:
    """The report's run in a few words: its preset (a report that names none predates the
    presets, so ran the paper's), budget and seeds."""
    preset = re.search(r"Preset `(\w+)`", report)
    budget, seeds = re.search(r"[Bb]udget `(\w+)`", report), re.search(r"(\d+) seed", report)
    words = [f"{preset[1] if preset else 'paper'} preset"]
    words += [f"{budget[1]} budget"] if budget else []
    words += [f"{seeds[1]} seeds"] if seeds else []
    return ", ".join(words)


def table(sources: list[str], root: Path = Path()) -> str:
    """The verdict table of the reports `sources` (paths below `root`), in their order:
    one row per check, the run it comes from and the report's own evidence."""
    out = ["| figure | check | verdict | run | evidence |", "|---|---|---|---|---|"]
    for name in sources:
        text = (root / name).read_text()
        run = f"{_run(text)} (`{name}`)"
        out += [f"| {f} | {c} | {h} | {run} | {e} |" for f, c, h, e in checks_of(text)]
    return "\n".join(out)


def render(doc: str, root: Path = Path()) -> str:
    """`doc` with its verdict block regenerated from the reports its marker names."""
    m = BEGIN.search(doc)
    if m is None or END not in doc[m.end() :]:
        raise ValueError(f"no verdict block ('<!-- verdicts: REPORTS -->' ... {END!r})")
    end = doc.index(END, m.end())
    return doc[: m.end()] + "\n" + table(m["sources"].split(), root) + "\n" + doc[end:]


def main(argv: list[str] | None = None) -> int:
    """Rewrite the verdict block of each doc named on the command line."""
    for name in argv if argv is not None else sys.argv[1:]:
        path = Path(name)
        path.write_text(render(path.read_text()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
