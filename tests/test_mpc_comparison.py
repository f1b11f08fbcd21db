"""The controller comparison of the experiments: comparisons groups, the side-by-side table, the overlay."""

from __future__ import annotations

import json

import pytest
from pamplate_bringup.experiments import load_comparisons, write_comparisons
from pamplate_bringup.report import main as report_main
from pamplate_bringup.scenario import ScenarioError, load_scenarios
from ros_processes import CONFIG
from test_report import synthetic_bag


def test_the_shipped_file_compares_the_two_laws_on_the_same_experiment():
    scenarios = load_scenarios(CONFIG / "experiments.yaml")
    (members,) = load_comparisons(CONFIG / "experiments.yaml", scenarios).values()
    lqr, mpc = (scenarios[m] for m in members)
    assert (lqr.parameters["controller"]["law"], mpc.parameters["controller"]["law"]) == ("lqr", "mpc")
    assert lqr.events == mpc.events and lqr.duration == mpc.duration
    assert lqr.parameters["reference"] == mpc.parameters["reference"]


def test_a_comparison_of_unknown_scenarios_is_refused(tmp_path):
    path = tmp_path / "experiments.yaml"
    path.write_text((CONFIG / "experiments.yaml").read_text() + "  typo: [law_lqr, law_mcp]\n")
    with pytest.raises(ScenarioError, match="comparison typo needs two or more"):
        load_comparisons(path, load_scenarios(path))


def test_each_group_that_ran_gets_a_table_and_an_overlay(tmp_path):
    for name in ("a", "b", "c"):
        synthetic_bag(tmp_path / name / "bag")
    rows = [{"scenario": n, "exit_code": code} for n, code in (("a", 0), ("b", 0), ("c", 1))]
    write_comparisons({"ab": ["a", "b"], "ac": ["a", "c"]}, rows, tmp_path)
    assert not (tmp_path / "compare-ac").exists()  # c failed: nothing to compare
    out = tmp_path / "compare-ab"
    table = (out / "comparison.md").read_text().splitlines()
    assert "| metric | a | b |" in table
    assert "| settling [s] | 1.20 | 1.20 |" in table  # the synthetic run's closed-form 1.198 s
    assert "| tracking RMS [mm] | 6.28 | 6.28 |" in table
    assert set(json.loads((out / "comparison.json").read_text())) == {"a", "b"}
    assert (out / "overlay.png").stat().st_size > 20_000  # drawn, not an empty frame


def test_report_compare_cli(tmp_path, capsys):
    bags = [str(synthetic_bag(tmp_path / name / "bag")) for name in ("lqr_run", "mpc_run")]
    assert report_main(["--compare", *bags, "--out", str(tmp_path / "cmp")]) == 0
    assert "| metric | lqr_run | mpc_run |" in (tmp_path / "cmp" / "comparison.md").read_text()
    with pytest.raises(SystemExit):
        report_main(bags)  # two bags without --compare
