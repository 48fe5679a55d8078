"""docs/reproduction.md's verdict table is the reports' (`experiments.verdicts`): parsed
from a report's check table, regenerated in place, and checked against the stored
reports."""

from __future__ import annotations

from pathlib import Path

import pytest

from uav_iscc.experiments import verdicts

ROOT = Path(__file__).resolve().parents[1]
REPORT = """# Reproduction report

Preset `tuned`, budget `quick`, 2 seed(s), backend `local`: 4 trials.

| figure | check | holds | evidence |
|---|---|---|---|
| 5 | weighted energy grows with K | yes | atb-mappo: 1 -> 2 |
| 6 | MU energy falls with M | **no** | a: 3 -> 4 (first failing step: x=1 -> x=2) |

## Fig. 5: ...
| not | a | check | row |
"""


def test_checks_of_reads_the_check_table_only():
    """The two rows of the check table, split into their four cells (the evidence keeps its
    own punctuation); the later table of the report is not read."""
    assert verdicts.checks_of(REPORT) == [
        ["5", "weighted energy grows with K", "yes", "atb-mappo: 1 -> 2"],
        ["6", "MU energy falls with M", "**no**", "a: 3 -> 4 (first failing step: x=1 -> x=2)"],
    ]
    with pytest.raises(ValueError, match="no check table"):
        verdicts.checks_of("# Reproduction report\n")


def test_render_replaces_the_block_and_is_idempotent(tmp_path):
    """A doc whose block holds a hand-written verdict gets the report's rows instead, with
    the run named; rendering twice changes nothing; the text around the block stays."""
    (tmp_path / "r.md").write_text(REPORT)
    block = "<!-- verdicts: r.md -->\n| 5 | grows | yes, by hand |\n<!-- verdicts: end -->\n"
    doc = f"intro\n{block}rest\n"
    out = verdicts.render(doc, tmp_path)
    assert out.startswith("intro\n<!-- verdicts: r.md -->\n| figure | check | verdict |")
    assert out.endswith("<!-- verdicts: end -->\nrest\n") and "by hand" not in out
    run = "tuned preset, quick budget, 2 seeds (`r.md`)"
    assert f"| 6 | MU energy falls with M | **no** | {run} | a: 3 -> 4" in out
    assert verdicts.render(out, tmp_path) == out
    with pytest.raises(ValueError, match="no verdict block"):
        verdicts.render("no markers\n", tmp_path)


def test_the_docs_verdicts_are_the_stored_reports():
    """docs/reproduction.md's block is what the stored reports give: a verdict edited by
    hand, or a report rerun without regenerating the doc, fails here (fix: python -m
    uav_iscc.experiments.verdicts docs/reproduction.md)."""
    doc = (ROOT / "docs" / "reproduction.md").read_text()
    assert verdicts.render(doc, ROOT) == doc
