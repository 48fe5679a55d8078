"""Learning curves over several runs: the mean and std are the runs' row by row."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from uav_iscc import cli, plots

COLS = ["update", "env_steps", "charts/reward_mu", "env/objective"]


def _run(d: Path, rewards: list[float], objectives: list[float]) -> Path:
    d.mkdir(parents=True)
    with open(d / "metrics.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(COLS)
        for i, (r, o) in enumerate(zip(rewards, objectives, strict=True)):
            w.writerow([i + 1, 100 * (i + 1), r, o])
    return d


def _rows(d: Path) -> list[dict[str, str]]:
    with open(d / "metrics.csv") as fh:
        return list(csv.DictReader(fh))


def test_runs_band_by_hand_and_cut_to_the_shortest_run(tmp_path):
    """The mean over runs at each step (cut to the shortest run), its bootstrap interval
    around it (within the runs' range), the point itself for one run, and a window mean."""
    a = _run(tmp_path / "a", [-1.0, -0.5, -0.2], [4.0, 3.0, 2.0])
    b = _run(tmp_path / "b", [-3.0, -1.5], [6.0, 5.0])
    x, mean, lo, hi = plots.runs_band([_rows(a), _rows(b)], "charts/reward_mu")
    np.testing.assert_array_equal(x, [100.0, 200.0])
    np.testing.assert_allclose(mean, [-2.0, -1.0])
    assert np.all(lo <= mean) and np.all(mean <= hi) and np.all(lo < hi)
    assert np.all(lo >= [-3.0, -1.5]) and np.all(hi <= [-1.0, -0.5])
    _, m1, lo1, hi1 = plots.runs_band([_rows(a)], "env/objective")
    np.testing.assert_allclose(m1, [4.0, 3.0, 2.0])
    np.testing.assert_array_equal(lo1, m1)
    np.testing.assert_array_equal(hi1, m1)
    xs, ms, _, _ = plots.runs_band([_rows(a)], "env/objective", smooth=2)
    np.testing.assert_allclose(xs, [150.0, 250.0])
    np.testing.assert_allclose(ms, [3.5, 2.5])


def test_curves_command_writes_a_png_and_refuses_a_non_run(tmp_path, capsys):
    a = _run(tmp_path / "a", [-1.0, -0.5, -0.2, -0.1], [4.0, 3.0, 2.0, 1.0])
    b = _run(tmp_path / "b", [-2.0, -1.0, -0.4, -0.2], [5.0, 4.0, 3.0, 2.0])
    png = tmp_path / "c.png"
    assert cli.main(["curves", str(a), str(b), "--out", str(png), "--smooth", "2"]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert cli.main(["curves", str(tmp_path / "nope"), "--out", str(png)]) == 2
    assert "no metrics.csv" in capsys.readouterr().err
    assert cli.main(["curves", str(a), "--smooth", "0"]) == 2
    assert "--smooth" in capsys.readouterr().err


@pytest.mark.parametrize("smooth", [1, 3])
def test_learning_curves_of_one_run(tmp_path, smooth):
    a = _run(tmp_path / "a", [-1.0, -0.5, -0.2, -0.1], [4.0, 3.0, 2.0, 1.0])
    out = plots.learning_curves(a / "metrics.csv", tmp_path / "one.png", smooth=smooth)
    assert out.stat().st_size > 0
