"""The per-update log (metrics.csv): written, appended, read back and truncated by one module."""

from uav_iscc import runlog


def test_log_round_trip_and_truncation_keep_the_header(tmp_path):
    path = tmp_path / runlog.FILE
    fields = ["update", "env_steps", "charts/reward_mu"]
    runlog.start(path, fields)
    assert runlog.read(path) == []
    for u in (1, 2, 3):
        runlog.append(path, fields, {"update": u, "env_steps": 40 * u, "charts/reward_mu": -u})
    runlog.append(path, fields, {"update": 4, "env_steps": 160})  # a column it did not log
    rows = runlog.read(path)
    assert [r["update"] for r in rows] == ["1", "2", "3", "4"]
    assert list(rows[0]) == fields and rows[3]["charts/reward_mu"] == ""
    runlog.truncate(path, 2)
    assert [r["update"] for r in runlog.read(path)] == ["1", "2"]
    runlog.truncate(path, 0)  # every row dropped: the header stays
    assert runlog.read(path) == [] and path.read_text().splitlines() == [",".join(fields)]
    runlog.truncate(tmp_path / "absent.csv", 1)  # nothing to do
