"""ROS parameters plant.*: declared with descriptors, defaults from the YAML, validated."""

from dataclasses import fields

import pytest
import rclpy
from pamplate_sim.plant import PlantParams, load_plant_params
from pamplate_sim.plant_parameters import declare_plant_parameters
from rclpy.parameter import Parameter
from ros_processes import CONFIG


@pytest.fixture
def make_node(ros_domain):
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain)
    nodes = []

    def make(*overrides):
        node = rclpy.create_node("plant_parameters_probe", context=context, parameter_overrides=list(overrides))
        nodes.append(node)
        return node

    try:
        yield make
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.shutdown(context=context)


def test_defaults_are_the_yaml_and_descriptors_carry_units(make_node):
    node = make_node()
    assert declare_plant_parameters(node) == load_plant_params(CONFIG / "plant.yaml")
    for f in fields(PlantParams):
        descriptor = node.describe_parameter(f"plant.{f.name}")
        assert descriptor.description.endswith(f"[{f.metadata['unit']}]")
        assert len(descriptor.description) > 10
        (bounds,) = descriptor.floating_point_range  # every plant parameter has a range
        assert bounds.from_value <= getattr(load_plant_params(CONFIG / "plant.yaml"), f.name) <= bounds.to_value


def test_override_is_used(make_node):
    node = make_node(Parameter("plant.ball_mass", value=0.1))
    assert declare_plant_parameters(node).ball_mass == 0.1


@pytest.mark.parametrize(
    "name, value, words",
    [
        ("plate_mass", -2.7, "plant.plate_mass must be within 0.05 to 50 kg, got -2.7"),
        ("valve_time_constant", 0.0, "plant.valve_time_constant must be within 0.0001 to 10 s"),
        ("ball_radius", float("nan"), "plant.ball_radius must be within"),
        ("plate_mass", 3, "plant.plate_mass must be a real number, written with a decimal point"),
        ("valve_neutral_voltage", 11.0, "plant.valve_min_voltage < plant.valve_neutral_voltage"),
    ],
)
def test_bad_start_up_value_names_the_parameter(make_node, name, value, words):
    node = make_node(Parameter(f"plant.{name}", value=value))
    with pytest.raises(ValueError, match=words.replace(".", r"\.")):
        declare_plant_parameters(node)


def test_run_time_change_is_validated_then_reported(make_node):
    node = make_node()
    seen = []
    declare_plant_parameters(node, on_change=seen.append)
    result = node.set_parameters([Parameter("plant.ball_mass", value=-1.0)])[0]
    assert not result.successful and "plant.ball_mass out of range" in result.reason
    result = node.set_parameters([Parameter("plant.valve_max_voltage", value=4.0)])[0]  # in range, below neutral
    assert not result.successful and "plant.valve_neutral_voltage < plant.valve_max_voltage" in result.reason
    assert node.get_parameter("plant.ball_mass").value == 0.067 and seen == []
    assert node.set_parameters([Parameter("plant.ball_mass", value=0.05)])[0].successful
    assert [p.ball_mass for p in seen] == [0.05]
