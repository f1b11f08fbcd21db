"""The record of how an experiment was run, stored with its bag (no ROS).

Every YAML file each node was started with (verbatim), the parameter overrides, the
exact command lines, the scenario, and the git revision of the code.
"""

from __future__ import annotations

import dataclasses
import os
import platform
import subprocess
import sys
from collections.abc import Mapping, Sequence
from datetime import datetime
from pathlib import Path

import yaml

from pamplate_bringup.graph import NodeSpec
from pamplate_bringup.scenario import Scenario


def runs_dir() -> Path:
    """Where runs go: $PAMPLATE_RUNS, else runs/ of the workspace (git-ignored), else ./runs."""
    if os.environ.get("PAMPLATE_RUNS"):
        return Path(os.environ["PAMPLATE_RUNS"])
    return Path(os.environ.get("PAMPLATE_ROOT", ".")) / "runs"


def git_revision(directory: Path) -> dict[str, object]:
    """Commit and dirty flag of the checkout holding ``directory`` (symlinks followed)."""
    where = Path(directory).resolve()
    if where.is_file():
        where = where.parent
    try:
        def git(*args: str) -> str:
            return subprocess.run(["git", "-C", str(where), *args], capture_output=True, text=True,
                                  check=True, timeout=10).stdout.strip()
        commit = git("rev-parse", "HEAD")
        changed = git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return {"commit": "unknown", "note": f"{where} is not in a git checkout (or git is missing)"}
    return {"commit": commit, "dirty": bool(changed), "changed_files": changed.splitlines()}


class _Literal(str):
    """A multi-line string dumped as a YAML block, so the stored files stay readable."""


def _literal(dumper: yaml.SafeDumper, text: _Literal):
    return dumper.represent_scalar("tag:yaml.org,2002:str", text, style="|")


class _Dumper(yaml.SafeDumper):
    pass


_Dumper.add_representer(_Literal, _literal)


def experiment_record(graph: Sequence[NodeSpec], commands: Mapping[str, Sequence[str]], config_dir: Path,
                      overrides_dir: Path, scenario: Scenario, argv: Sequence[str]) -> dict:
    nodes = {}
    for spec in graph:
        nodes[spec.name] = {
            "package": spec.package,
            "executable": spec.executable,
            "command": list(commands[spec.name]),
            "params_files": {str(path): _Literal(path.read_text()) for path in
                             [*spec.params_files(config_dir), spec.overrides_file(overrides_dir)] if path},
            "overrides": dict(spec.parameters),
        }
    scenario_fields = dataclasses.asdict(scenario)
    scenario_fields["events"] = [{"at": e.at, e.kind: dict(e.arguments)} for e in scenario.events]
    return {
        "pamplate_experiment": 1,
        "started": datetime.now().astimezone().isoformat(timespec="seconds"),
        "command": list(argv),
        "scenario": scenario_fields,
        "git": git_revision(config_dir / "plant.yaml"),
        "host": platform.node(),
        "python": sys.version.split()[0],
        "ros": {key: os.environ.get(key, "") for key in
                ("ROS_DISTRO", "ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "RMW_IMPLEMENTATION")},
        "nodes": nodes,
    }


def dump(record: Mapping) -> str:
    return yaml.dump(dict(record), Dumper=_Dumper, sort_keys=False, allow_unicode=True, width=100)
