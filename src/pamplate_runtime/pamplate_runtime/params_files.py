"""The ROS parameters a node is given, checked before and after rcl reads them (no ROS).

rcl reads ``--params-file`` at ``rclpy.init`` and raises a long traceback for a file that
is missing or not YAML; it ignores silently a section whose key matches no node, an
empty file, and every parameter name the node never declares. The functions here find
those cases and say each in one line (a ValueError), naming the file, the key or the
parameter and, for a misspelt name, the nearest valid one.
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

ROS_ARGS, END_ROS_ARGS, PARAMS_FILE = "--ros-args", "--", "--params-file"
SECTION = "ros__parameters"


def params_file_paths(argv: Sequence[str]) -> list[str]:
    """The ``--params-file`` paths in ``--ros-args ... [--]`` sections of ``argv``, in order."""
    paths, in_ros_args = [], False
    items = iter(argv)
    for item in items:
        if item == ROS_ARGS:
            in_ros_args = True
        elif item == END_ROS_ARGS:
            in_ros_args = False
        elif in_ros_args and item == PARAMS_FILE:
            path = next(items, None)
            if path is None:
                raise ValueError(f"{PARAMS_FILE} needs a file name")
            paths.append(path)
    return paths


def read_params_file(path: str | Path) -> dict[str, dict[str, Any]]:
    """``{node key: flat parameters}`` of a parameters file; ValueError in one line if it is
    missing, not YAML, empty, or not ``<node key>: {ros__parameters: {...}}``."""
    try:
        text = Path(path).read_text()
    except OSError as error:
        raise ValueError(f"params file {path}: {error.strerror}") from None
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f" (line {mark.line + 1})" if mark is not None else ""
        raise ValueError(f"params file {path}: not valid YAML{where}: {getattr(error, 'problem', error)}") from None
    if document is None:
        raise ValueError(f"params file {path} is empty: expected '<node name>: {SECTION}: ...'")
    if not isinstance(document, Mapping):
        raise ValueError(f"params file {path}: expected a mapping '<node name>: {SECTION}: ...', "
                         f"got a {type(document).__name__}")
    sections = {}
    for key, body in document.items():
        if not isinstance(body, Mapping) or set(body) != {SECTION} or not isinstance(body[SECTION], Mapping):
            raise ValueError(f"params file {path}: key {key!r} must hold exactly '{SECTION}:' with a mapping")
        sections[str(key)] = flatten(body[SECTION])
    return sections


def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}}`` -> ``{"a.b": 1}`` (how ROS names nested YAML parameters)."""
    flat = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten(value, name + "."))
        else:
            flat[name] = value
    return flat


def key_applies(key: str, fully_qualified_name: str) -> bool:
    """Whether rcl applies the section ``key`` to the node ``/ns/name``: ``*`` stands for one
    name token, ``**`` for any number of them; a key without a leading ``/`` is absolute."""
    pattern = "".join(
        "(/[^/]+)*" if token == "**" else "/[^/]+" if token == "*" else "/" + re.escape(token)
        for token in key.strip("/").split("/")
    )
    return re.fullmatch(pattern, fully_qualified_name) is not None


def looks_meant_for(key: str, name: str) -> bool:
    """Whether the last name token of section ``key`` looks like the node name ``name``
    (the same, or a typo of it: ``contoller``)."""
    last = key.rstrip("/").rsplit("/", 1)[-1]
    return bool(difflib.get_close_matches(last, [name], n=1, cutoff=0.75))


def check_sections(files: Mapping[str, Mapping[str, Mapping[str, Any]]], fully_qualified_name: str) -> None:
    """Each file given must hold a section for this node, and no key that looks meant for it
    but does not apply (``contoller``, or ``controller`` when the node runs in a namespace)."""
    name = fully_qualified_name.rsplit("/", 1)[-1]
    for path, sections in files.items():
        for key in sections:
            if key_applies(key, fully_qualified_name):
                continue
            if looks_meant_for(key, name):
                same = key.rstrip("/").rsplit("/", 1)[-1] == name
                hint = f"'/**/{name}'" if same else f"'{name}' (or '/**/{name}' in any namespace)"
                raise ValueError(f"params file {path}: key {key!r} does not apply to node {fully_qualified_name}; "
                                 f"did you mean {hint}?")
        if not any(key_applies(key, fully_qualified_name) for key in sections):
            raise ValueError(f"params file {path} has no section for node {fully_qualified_name} "
                             f"(keys: {', '.join(sections)}); key it '/**/{name}'")


#: How to write a value of each kind.
AS = {"int": "an integer (no decimal point)", "float": "a real number (with a decimal point)",
      "bool": "true or false", "str": "a string"}


def kind(value: Any) -> str:
    """The ROS parameter type a YAML value becomes: bool, int, float, str, or a list of one."""
    if isinstance(value, (list, tuple)):
        return f"list of {kind(value[0])}" if value else "list"
    return type(value).__name__


def check_layering(files: Mapping[str, Mapping[str, Mapping[str, Any]]], fully_qualified_name: str,
                   applied: Mapping[str, Any]) -> None:
    """ValueError if a file gives a parameter a value of another type than the one rcl applied:
    rcl keeps an earlier file's integer when a later file layers a real number on it (and
    the node would run on the earlier value without a word)."""
    for path, sections in files.items():
        for key, parameters in sections.items():
            if not key_applies(key, fully_qualified_name):
                continue
            for name, value in parameters.items():
                if name not in applied or [] in (value, applied[name]):  # an empty list has no element type
                    continue
                have = kind(applied[name])
                if kind(value) != have:
                    raise ValueError(f"params file {path}: {name}: {value!r} ({kind(value)}) was dropped by rcl, which "
                                     f"kept {applied[name]!r} ({have}) from another file: write {AS.get(have, have)}")


def nearest(name: str, candidates: Iterable[str]) -> str | None:
    """The candidate most like ``name`` (difflib): a close one, else the closest under the
    same dotted prefix (``circle.raduis`` -> ``circle.radius``); None if neither."""
    candidates = list(candidates)
    parent = name.rpartition(".")[0]
    siblings = [c for c in candidates if parent and c.rpartition(".")[0] == parent]
    for pool, cutoff in ((candidates, 0.6), (siblings, 0.0)):
        match = difflib.get_close_matches(name, pool, n=1, cutoff=cutoff)
        if match:
            return match[0]
    return None


def check_known(given: Iterable[str], declared: Iterable[str], node: str) -> None:
    """ValueError naming the first parameter in ``given`` that ``node`` does not declare."""
    declared = sorted(declared)
    for name in sorted(given):
        if name not in declared:
            close = nearest(name, declared)
            hint = f"; did you mean '{close}'?" if close else " (none of its parameters is close)"
            raise ValueError(f"unknown parameter '{name}' for node {node}{hint}")


def node_key(name: str) -> str:
    """The key of a node's section in the shipped files: ``/**/<name>``, so that the file
    applies in any namespace (``-r __ns:=/rig1``) and to no other node."""
    return f"/**/{name}"
