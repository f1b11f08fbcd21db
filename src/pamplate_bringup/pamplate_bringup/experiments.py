"""``experiments``: run scenarios one after the other, one bag and report each, and a summary.

    experiments                          # every scenario of config/experiments.yaml
    experiments --only demo circle       # some of them
    experiments --file my.yaml --out runs/sweep1

Each scenario runs as its own launcher process (``launch --scenario NAME --record
OUT/NAME``); the summary table (Markdown and JSON) goes to OUT. A ``comparisons:`` group
of the file (name: [scenario, ...], the same experiment under different settings) whose
scenarios all ran gets OUT/compare-NAME: a side-by-side table and an overlay figure.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

import yaml

from pamplate_bringup.launcher import default_config_dir, default_run_dir
from pamplate_bringup.processes import executable
from pamplate_bringup.report import ReportError, write_comparison
from pamplate_bringup.scenario import ScenarioError, load_scenarios

#: Summary columns: (title, path into metrics.json, scale, digits).
COLUMNS = (
    ("settling [s]", ("settling", "settling_time_s"), 1.0, 2),
    ("overshoot [%]", ("settling", "overshoot_percent"), 1.0, 1),
    ("steady-state [mm]", ("settling", "steady_state_error_m"), 1e3, 2),
    ("tracking RMS [mm]", ("tracking", "rms_error_m"), 1e3, 2),
    ("tracking max [mm]", ("tracking", "max_error_m"), 1e3, 2),
    ("valve x RMS [V]", ("control_effort", "valve_x", "rms_from_neutral_V"), 1.0, 3),
    ("valve y RMS [V]", ("control_effort", "valve_y", "rms_from_neutral_V"), 1.0, 3),
)


def _lookup(metrics: dict, path: tuple[str, ...]):
    for key in path:
        if not isinstance(metrics, dict) or key not in metrics:
            return None
        metrics = metrics[key]
    return metrics


def summary_row(name: str, exit_code: int, run_dir: Path) -> dict:
    """One scenario's line: its outcome and headline metrics (None where not measured)."""
    metrics_file = run_dir / "report" / "metrics.json"
    metrics = json.loads(metrics_file.read_text()) if metrics_file.is_file() else {}
    row = {"scenario": name, "exit_code": exit_code, "run": str(run_dir)}
    for title, path, _, _ in COLUMNS:
        row[title] = _lookup(metrics, path)
    if metrics.get("settling") and not metrics["settling"].get("settled"):
        row["settling [s]"] = "not settled"
    row["faults"] = sorted((metrics.get("faults") or {}).get("controller", {}))
    return row


def _cell(value, scale: float, digits: int) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if isinstance(value, str):
        return value
    return f"{value * scale:.{digits}f}"


def summary_markdown(rows: list[dict]) -> str:
    titles = ["scenario", "result", *(c[0] for c in COLUMNS), "faults"]
    lines = ["| " + " | ".join(titles) + " |", "|" + " --- |" * len(titles)]
    for row in rows:
        result = "ok" if row["exit_code"] == 0 else f"FAILED ({row['exit_code']})"
        cells = [row["scenario"], result, *(_cell(row[t], s, d) for t, _, s, d in COLUMNS),
                 ", ".join(row["faults"]) or "none"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def load_comparisons(path: Path, scenarios) -> dict[str, list[str]]:
    """The ``comparisons:`` groups of an experiments file (each names two or more scenarios)."""
    groups = (yaml.safe_load(Path(path).read_text()) or {}).get("comparisons") or {}
    if not isinstance(groups, dict):
        raise ScenarioError(f"{path}: comparisons must map a name to a list of scenarios")
    for name, members in groups.items():
        if not isinstance(members, list) or len(members) < 2 or any(m not in scenarios for m in members):
            raise ScenarioError(f"{path}: comparison {name} needs two or more of the scenarios {list(scenarios)}")
    return {str(k): [str(m) for m in v] for k, v in groups.items()}


def write_comparisons(groups: dict[str, list[str]], rows: list[dict], out: Path) -> None:
    """A comparison for every group whose scenarios all ran successfully."""
    ok = {row["scenario"] for row in rows if row["exit_code"] == 0}
    for name, members in groups.items():
        if not set(members) <= ok:
            continue
        try:
            written = write_comparison({m: out / m / "bag" for m in members}, out / f"compare-{name}")
        except ReportError as error:
            print(f"[experiments] comparison {name}: {error}", flush=True)
            continue
        print(f"[experiments] comparison {name}: {written}", flush=True)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="experiments", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--file", type=Path, help="scenarios (default: the installed config/experiments.yaml)")
    p.add_argument("--only", nargs="+", metavar="NAME", help="run only these scenarios, in this order")
    p.add_argument("--out", type=Path, help="output directory (default: runs/<date-time>-experiments)")
    p.add_argument("--list", action="store_true", help="list the scenarios and exit")
    p.add_argument("--lockstep", action="store_true", help="each run in lock-step (launch --lockstep)")
    p.add_argument("--startup-timeout", type=float, help="[s] passed to each launch")
    args = p.parse_args(argv)
    path = args.file or default_config_dir() / "experiments.yaml"
    try:
        scenarios = load_scenarios(path)
        comparisons = load_comparisons(path, scenarios)
        names = args.only or list(scenarios)
        unknown = [n for n in names if n not in scenarios]
        if unknown:
            raise ScenarioError(f"{path}: no scenario(s) {unknown}; there are {list(scenarios)}")
    except ScenarioError as error:
        print(f"experiments: {error}", file=sys.stderr)
        return 2
    if args.list:
        for name, scenario in scenarios.items():
            print(f"{name:16s} {scenario.duration or 0:6.1f} s  {scenario.description}")
        return 0
    out = args.out or default_run_dir("experiments")
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    interrupted = False
    for name in names:
        print(f"[experiments] {name}: {scenarios[name].description}", flush=True)
        command = [str(executable("pamplate_bringup", "launch")), "--scenario", name, "--experiments",
                   str(path), "--record", str(out / name), *(["--lockstep"] if args.lockstep else []),
                   *(["--startup-timeout", str(args.startup_timeout)] if args.startup_timeout else [])]
        process = subprocess.Popen(command)
        try:
            code = process.wait()
        except KeyboardInterrupt:  # the launcher got the Ctrl-C too and stops its graph
            code = process.wait()
            interrupted = True
        rows.append(summary_row(name, code, out / name))
        if interrupted:
            print("[experiments] interrupted: the remaining scenarios are not run", flush=True)
            break
    table = summary_markdown(rows)
    (out / "summary.md").write_text(f"# Experiments from `{path}`\n\n{table}")
    (out / "summary.json").write_text(json.dumps(rows, indent=2) + "\n")
    print(table, flush=True)
    write_comparisons(comparisons, rows, out)
    print(f"[experiments] summary: {out / 'summary.md'} and summary.json", flush=True)
    return 0 if all(r["exit_code"] == 0 for r in rows) and not interrupted else 1


if __name__ == "__main__":
    sys.exit(main())
