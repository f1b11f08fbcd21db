"""Batch mode: scenarios from a YAML file, one bag and one report each, and a summary table."""

from __future__ import annotations

import json
import subprocess

import yaml
from pamplate_bringup.experiments import summary_markdown, summary_row
from pamplate_bringup.report import write_report
from ros_processes import STARTUP, executable, isolated_env, start, stop, wait_for
from test_report import synthetic_bag

DURATION = 3.0  # [s] simulated, per scenario (lock-step)
BATCH_TIMEOUT = 280.0  # [s] wall, two whole graphs one after the other: inside pytest-timeout's 300 s


def test_summary_rows_take_the_headline_metrics(tmp_path):
    run = tmp_path / "good"
    written = write_report(synthetic_bag(run / "bag"), run / "report")
    row = summary_row("good", 0, run)
    assert row["settling [s]"] == written.metrics["settling"]["settling_time_s"]
    assert row["tracking RMS [mm]"] == written.metrics["tracking"]["rms_error_m"]
    assert row["faults"] == ["ball_lifted"]
    failed = summary_row("broken", 1, tmp_path / "missing")
    assert failed["settling [s]"] is None and failed["faults"] == []
    table = summary_markdown([row, failed])
    lines = table.splitlines()
    assert lines[0].startswith("| scenario | result | settling [s]")
    assert lines[2].startswith("| good | ok | 1.20 | 0.0 |") and "| 6.28 |" in lines[2] and "ball_lifted" in lines[2]
    assert lines[3].startswith("| broken | FAILED (1) | - | - |")


def test_list_and_unknown_scenarios(tmp_path):
    exe = str(executable("pamplate_bringup", "experiments"))
    listed = subprocess.run([exe, "--list"], capture_output=True, text=True, timeout=STARTUP)
    assert listed.returncode == 0
    assert "demo" in listed.stdout and "heavy_ball" in listed.stdout
    unknown = subprocess.run([exe, "--only", "nosuch"], capture_output=True, text=True, timeout=STARTUP)
    assert unknown.returncode == 2 and "nosuch" in unknown.stderr


def test_batch_runs_every_scenario_and_writes_the_summary(ros_node, tmp_path):
    scenarios = tmp_path / "batch.yaml"
    scenarios.write_text(yaml.safe_dump({"defaults": {"duration": DURATION}, "scenarios": {
        "placed": {"parameters": {"reference": {"trajectory": "center"}},
                   "events": [{"at": 0.5, "place_ball": {"x": 0.05, "y": 0.05}}]},
        "pushed": {"parameters": {"reference": {"trajectory": "center"}},
                   "events": [{"at": 1.0, "push": {"dvx": 0.1}}]},
    }}))
    out = tmp_path / "out"
    log = tmp_path / "batch.log"
    batch = start("pamplate_bringup", "experiments", "--lockstep", "--startup-timeout", str(STARTUP),
                  "--file", str(scenarios), "--out", str(out),
                  env=isolated_env(ros_node.domain_id), log=log)
    try:
        assert wait_for(lambda: batch.poll() is not None, timeout=BATCH_TIMEOUT), \
            log.read_text()[-3000:]
    finally:
        code = stop(batch)
    assert code == 0, log.read_text()[-5000:]
    rows = json.loads((out / "summary.json").read_text())
    assert [r["scenario"] for r in rows] == ["placed", "pushed"]
    for name in ("placed", "pushed"):
        assert (out / name / "bag" / "metadata.yaml").is_file()
        assert (out / name / "report" / "figures" / "overview.png").is_file()
        metrics = json.loads((out / name / "report" / "metrics.json").read_text())
        assert metrics["events"][0]["kind"] == ("place_ball" if name == "placed" else "push")
    summary = (out / "summary.md").read_text()
    assert "| placed | ok |" in summary and "| pushed | ok |" in summary
