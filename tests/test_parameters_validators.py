"""The parameter validators (no ROS): property-based, each against an independent oracle."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import yaml
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from pamplate_control.config import (
    ControllerConfig,
    check_sample_ages,
    design,
    read_controller_parameters,
    read_parameters,
)
from pamplate_control.estimator import MAX_SAMPLE_AGE, TABLE_SIZE, TIME_QUANTUM
from pamplate_control.reference_config import PARAMETERS as REFERENCE_PARAMETERS
from pamplate_control.reference_config import trajectory as reference_trajectory
from pamplate_runtime.config import Range, same_type, type_error
from pamplate_runtime.params_files import (
    check_known,
    check_layering,
    check_sections,
    key_applies,
    kind,
    looks_meant_for,
    nearest,
    node_key,
    params_file_paths,
    read_params_file,
)
from pamplate_sim.batch import BatchPlant
from pamplate_sim.plant import load_plant_params
from ros_processes import CONFIG

from pamplate_control import parameter_ranges as control_ranges
from pamplate_driver import parameter_ranges as driver_ranges
from pamplate_sim import parameter_ranges as sim_ranges

token = st.text("abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=8)
namespace = st.lists(token, max_size=3).map(lambda parts: "".join(f"/{p}" for p in parts))
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
PLANT = load_plant_params(CONFIG / "plant.yaml")
CONTROLLER_VALUES = read_controller_parameters(CONFIG / "controller.yaml")


# Ranges ------------------------------------------------------------------------------

@given(a=finite, b=finite, value=st.one_of(finite, st.just(math.nan), st.just(math.inf)))
def test_a_range_accepts_exactly_the_values_between_its_bounds(a, b, value):
    low, high = min(a, b), max(a, b)
    bounds = Range(low, high)
    if low <= value <= high:
        bounds.check("p", value)
    else:
        with pytest.raises(ValueError, match=r"^p must be within .* got "):
            bounds.check("p", value, "m")


@given(values=st.lists(st.floats(-2.0, 2.0), min_size=1, max_size=5))
def test_a_range_checks_every_element_of_an_array(values):
    bounds = Range(-1.0, 1.0)
    if all(-1.0 <= v <= 1.0 for v in values):
        bounds.check("v", values)
    else:
        with pytest.raises(ValueError, match="v must be within -1 to 1"):
            bounds.check("v", values)


@given(value=st.one_of(st.text(min_size=1).filter(lambda t: not _is_number(t)), st.dictionaries(token, token)))
def test_a_range_says_a_non_number_is_of_the_wrong_type(value):
    with pytest.raises(TypeError, match="must be a number"):
        Range(0.0, 1.0).check("p", value)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def test_an_empty_range_is_refused():
    with pytest.raises(ValueError, match="empty range"):
        Range(1.0, 0.0)


TABLES = {**sim_ranges.PLANT, **sim_ranges.SIMULATOR, **driver_ranges.DRIVER, **control_ranges.CONTROLLER}


@pytest.mark.parametrize("name", sorted(TABLES))
def test_every_shipped_value_is_within_its_range(name):
    shipped = {**_flat("plant.yaml", "/**"), **_flat("simulator.yaml", node_key("simulator")),
               **_flat("driver.yaml", node_key("driver")), **_flat("controller.yaml", node_key("controller"))}
    if name in shipped:  # lqr.q / lqr.r are not given by default
        TABLES[name].check(name, shipped[name])


@pytest.mark.parametrize("name", sorted(control_ranges.REFERENCE))
def test_every_shipped_reference_value_is_within_its_range(name):
    control_ranges.REFERENCE[name].check(name, _flat("reference.yaml", node_key("reference"))[name])


def _flat(file_name: str, key: str) -> dict:
    from pamplate_runtime.params_files import flatten

    return flatten(yaml.safe_load((CONFIG / file_name).read_text())[key]["ros__parameters"])


def test_every_reference_parameter_with_a_number_has_a_range():
    numeric = {n for n in REFERENCE_PARAMETERS if n != "trajectory"}
    assert numeric == set(control_ranges.REFERENCE)


# Types -------------------------------------------------------------------------------

SCALARS = st.one_of(st.booleans(), st.integers(), finite, st.text(max_size=5))


@given(default=SCALARS, value=st.one_of(SCALARS, st.lists(finite, max_size=3)))
def test_the_type_hint_names_the_declared_type(default, value):
    if same_type(value, default):
        assert type(value) is type(default)
    else:
        message = str(type_error("p", value, default))
        expected = {bool: "true or false", int: "an integer", float: "a real number", str: "a string"}
        assert message.startswith(f"p must be {expected[type(default)]}")
        assert ("with a decimal point" in message) == (type(default) is float)


@given(value=st.lists(st.one_of(finite, st.integers()), max_size=4))
def test_a_double_array_takes_only_real_numbers(value):
    assert same_type(value, [0.5]) == all(type(v) is float for v in value)
    if not same_type(value, [0.5]):
        assert "list of real numbers" in str(type_error("q", value, [0.5]))


# Command lines and files -------------------------------------------------------------

@given(before=st.lists(token, max_size=3), files=st.lists(token, max_size=3), after=st.lists(token, max_size=3))
def test_params_files_are_read_from_the_ros_arguments_only(before, files, after):
    ros = [item for f in files for item in ("--params-file", f"{f}.yaml")]
    argv = ["node", *before, "--params-file", "not-ros.yaml", "--ros-args", *ros, "--", *after]
    assert params_file_paths(argv) == [f"{f}.yaml" for f in files]


def test_a_params_file_flag_without_a_file_is_refused():
    with pytest.raises(ValueError, match="needs a file name"):
        params_file_paths(["node", "--ros-args", "--params-file"])


@pytest.mark.parametrize("text, words", [
    ("", "is empty"),
    ("# only a comment\n", "is empty"),
    ("x: [", "not valid YAML"),
    ("- 1\n- 2\n", "expected a mapping"),
    ("controller:\n  rate: 1.0\n", "must hold exactly 'ros__parameters:'"),
    ("controller:\n  ros__parameters: 3\n", "must hold exactly 'ros__parameters:'"),
    ("controller:\n  ros__parameters: {}\n  extra: 1\n", "must hold exactly 'ros__parameters:'"),
])
def test_a_bad_params_file_is_named_in_one_line(tmp_path, text, words):
    path = tmp_path / "p.yaml"
    path.write_text(text)
    with pytest.raises(ValueError, match=words) as error:
        read_params_file(path)
    assert str(path) in str(error.value) and "\n" not in str(error.value)


def test_a_missing_params_file_is_named(tmp_path):
    with pytest.raises(ValueError, match="No such file"):
        read_params_file(tmp_path / "nope.yaml")


@given(tree=st.recursive(st.dictionaries(token, finite, max_size=3), lambda t: st.dictionaries(token, t, max_size=3)))
def test_a_params_file_is_read_flat_as_ros_names_it(tmp_path_factory, tree):
    path = tmp_path_factory.mktemp("p") / "p.yaml"
    path.write_text(yaml.safe_dump({"/**/n": {"ros__parameters": tree}}))

    def leaves(t, prefix=""):
        for k, v in t.items():
            yield from leaves(v, f"{prefix}{k}.") if isinstance(v, dict) else [(f"{prefix}{k}", v)]

    assert read_params_file(path) == {"/**/n": dict(leaves(tree))}


@given(ns=namespace, name=token)
def test_keys_apply_as_rcl_matches_them(ns, name):
    fqn = f"{ns}/{name}"
    assert key_applies("/**", fqn) and key_applies(f"/**/{name}", fqn) and key_applies(node_key(name), fqn)
    assert key_applies(fqn, fqn) and key_applies(fqn.lstrip("/"), fqn)
    assert key_applies(f"{ns}/*", fqn)
    assert not key_applies(f"/**/{name}x", fqn)
    assert key_applies(name, fqn) == (ns == "")  # a bare name is the root namespace's node only


@given(ns=namespace, name=token, other=token)
def test_a_file_must_hold_a_section_for_the_node(ns, name, other):
    # a key like this node's ('___' for '__') is reported as a typo: test_a_wrong_node_key_is_named
    assume(not looks_meant_for(other, name))
    fqn = f"{ns}/{name}"
    check_sections({"a.yaml": {"/**": {}}, "b.yaml": {node_key(name): {}, node_key(other): {}}}, fqn)
    with pytest.raises(ValueError, match=f"b.yaml has no section for node {fqn}|does not apply to node {fqn}"):
        check_sections({"b.yaml": {node_key(other): {}}}, fqn)


@pytest.mark.parametrize("key, fqn, words", [
    ("contoller", "/controller", "did you mean 'controller'"),
    ("controller", "/rig1/controller", "did you mean '/\\*\\*/controller'"),
    ("/rig2/controller", "/rig1/controller", "did you mean '/\\*\\*/controller'"),
    ("simulator", "/controller", "has no section for node /controller"),
])
def test_a_wrong_node_key_is_named(key, fqn, words):
    with pytest.raises(ValueError, match=words):
        check_sections({"c.yaml": {key: {"rate": 1.0}}}, fqn)


VALUES = st.one_of(st.booleans(), st.integers(), finite, token, st.lists(finite, min_size=1, max_size=3),
                   st.lists(st.integers(), min_size=1, max_size=3))


@given(name=token, first=VALUES, second=VALUES)
def test_a_value_rcl_dropped_for_its_type_is_named(name, first, second):
    """rcl applied ``first``; a second file that gives the same parameter another type was dropped."""
    files = {"a.yaml": {"/**": {name: first}}, "b.yaml": {node_key("n"): {name: second}, "/other": {name: "x"}}}
    if kind(first) == kind(second):
        check_layering(files, "/n", {name: first})
    else:
        with pytest.raises(ValueError, match=f"params file b.yaml: {name}: .* was dropped by rcl"):
            check_layering(files, "/n", {name: first})


NAMES = ["plant.ball_mass", "plant.ball_radius", "trajectory", "circle.radius", "circle.period", "rate"]


@given(name=st.sampled_from(NAMES), position=st.integers(0, 20), letter=st.sampled_from("aeiouxz"))
def test_a_one_letter_typo_finds_the_name_meant(name, position, letter):
    position %= len(name)
    typo = name[:position] + letter + name[position + 1:]
    assume(typo not in NAMES)
    found = nearest(typo, NAMES)
    assert found is not None
    # the name meant, or one just as close (a typo can land between two names)
    import difflib

    ratio = difflib.SequenceMatcher(None, typo, found).ratio()
    assert ratio >= difflib.SequenceMatcher(None, typo, name).ratio() - 1e-12


@pytest.mark.parametrize("typo, meant", [
    ("plant.bal_mass", "plant.ball_mass"), ("trajectroy", "trajectory"), ("circle.raduis", "circle.radius"),
])
def test_the_issues_typos_name_the_parameter_meant(typo, meant):
    with pytest.raises(ValueError, match=f"unknown parameter '{typo}' for node /n; did you mean '{meant}'"):
        check_known([typo], NAMES, "/n")


@given(given_names=st.sets(st.sampled_from(NAMES + ["x.y", "zzz"])))
def test_only_undeclared_names_are_refused(given_names):
    if given_names <= set(NAMES):
        check_known(given_names, NAMES, "/n")
    else:
        with pytest.raises(ValueError, match="unknown parameter '(x.y|zzz)'"):
            check_known(given_names, NAMES, "/n")


# Rules across parameters -------------------------------------------------------------

@given(tau=st.floats(1e-5, 1.0), step=st.floats(1e-5, 5e-3))
def test_the_valve_time_constant_must_be_two_integration_steps(tau, step):
    values = {"plant.valve_time_constant": tau, "integration_step": step}
    if tau >= 2 * step:
        sim_ranges.check_valve_step(values)
    else:
        with pytest.raises(ValueError, match="plant.valve_time_constant .* must be at least 2 x integration_step"):
            sim_ranges.check_valve_step(values)


def test_the_valve_step_rule_is_what_keeps_the_integrator_finite():
    """Below the rule's limit by the RK4 stability bound (2.79 steps per tau) the plant
    diverges; at the limit it reaches the valve's steady state."""
    step, command = 5e-3, np.array([[5.01, 4.99]])
    for tau, stays_finite in ((step / 3.0, False), (2 * step, True)):
        plant = BatchPlant(replace(PLANT, valve_time_constant=tau), np.zeros((1, 10)), dt=step)
        plant.advance(command, 0.5)
        settled = abs(plant.state[0, 8] - PLANT.valve_gain_x * 0.01) < 1.0
        assert settled == stays_finite, tau


def test_the_oldest_sample_is_bounded_by_the_estimators_tables():
    assert MAX_SAMPLE_AGE == pytest.approx((TABLE_SIZE - 1) * TIME_QUANTUM)


@given(timeout=st.floats(1e-3, 0.4), delay=st.floats(0.0, 0.05))
def test_the_fail_safe_timeouts_fit_the_tables(timeout, delay):
    values = {**CONTROLLER_VALUES, "failsafe.touchscreen_timeout": timeout, "estimator.imu_delay": delay}
    if timeout + delay <= MAX_SAMPLE_AGE:
        check_sample_ages(ControllerConfig.from_parameters(values))
    else:
        with pytest.raises(ValueError, match=r"failsafe.touchscreen_timeout \+ estimator.imu_delay = .* at most"):
            ControllerConfig.from_parameters(values)


@pytest.mark.parametrize("name", sorted(control_ranges.CONTROLLER))  # every one: a sample missed the lists
@settings(max_examples=3, deadline=None)
@given(factor=st.floats(1e-3, 1e3))
def test_the_controller_config_enforces_the_ranges(name, factor):
    values = dict(CONTROLLER_VALUES)
    if name.startswith("lqr."):
        values[name] = [factor * 1e10] * (10 if name == "lqr.q" else 2)
    else:
        default = CONTROLLER_VALUES[name]
        beyond = np.asarray(default, dtype=float) * factor * 1e3 + 1e3  # beyond every upper bound
        values[name] = beyond.tolist() if isinstance(default, list) else float(beyond)
    bounds = control_ranges.CONTROLLER[name]
    if np.all(np.asarray(values[name]) <= bounds.high):
        return
    with pytest.raises(ValueError, match=f"{name.replace('.', '[.]')} must be within"):
        ControllerConfig.from_parameters(values)


def test_a_per_axis_parameter_given_one_number_is_refused_by_name():
    # valve.* were one number for both axes until session 13: an old file says so, clearly
    for value in (0.05, [0.05], [0.05, 0.05, 0.05], ["a", 0.0], [True, 0.0]):
        with pytest.raises(ValueError, match=r"valve.dead_band must be a list of 2 numbers"):
            ControllerConfig.from_parameters({**CONTROLLER_VALUES, "valve.dead_band": value})
    config = ControllerConfig.from_parameters({**CONTROLLER_VALUES, "valve.dead_band": [0.05, 0.02]})
    assert config.valve.dead_band == (0.05, 0.02)


REFERENCE_VALUES = read_parameters(CONFIG / "reference.yaml", "reference")


@settings(max_examples=40, deadline=None)
@given(name=st.sampled_from(sorted(control_ranges.REFERENCE)), value=st.one_of(finite, st.integers(-10**6, 10**6)))
def test_the_reference_config_enforces_the_ranges(name, value):
    bounds = control_ranges.REFERENCE[name]
    value = int(value) if isinstance(REFERENCE_VALUES[name], int) else float(value)
    assume(not bounds.low <= value <= bounds.high)
    with pytest.raises(ValueError, match=f"{name.replace('.', '[.]')} must be within"):
        reference_trajectory({**REFERENCE_VALUES, name: value})


@pytest.mark.parametrize("name, value, culprit", [
    ("lqr.q", [-1.0] + [1.0] * 9, "lqr.q: Q must be positive semidefinite"),
    ("lqr.r", [1.0, -1.0], "lqr.r: R must be positive definite"),
    ("lqr.r", [1.0, 2.0, 3.0, 1.0], "lqr.r: R must be symmetric"),
])
def test_a_design_failure_names_the_parameter(name, value, culprit):
    config = ControllerConfig.from_parameters({**CONTROLLER_VALUES, name: value})
    with pytest.raises(ValueError, match=culprit):
        design(PLANT, config)


def test_an_unstabilizable_plant_is_named_as_such():
    config = ControllerConfig.from_parameters(CONTROLLER_VALUES)
    with pytest.raises(ValueError, match=r"plant\.\*"):
        design(PLANT.with_valve_gains(1e-300), config)


def test_empty_weights_mean_brysons_rule():
    explicit = ControllerConfig.from_parameters({**CONTROLLER_VALUES, "lqr.q": [], "lqr.r": []})
    assert explicit.q is None and explicit.r is None
