"""Every custom interface is importable after the build and survives CDR round trips."""

import math

import pytest
from rclpy.serialization import deserialize_message, serialize_message


def _filled(msg_type):
    from builtin_interfaces.msg import Time

    msg = msg_type()
    for index, (name, kind) in enumerate(msg_type.get_fields_and_field_types().items()):
        value = getattr(msg, name)
        if kind == "std_msgs/Header":
            value.stamp = Time(sec=1700000000 + index, nanosec=123456789)
            value.frame_id = "plate"
        elif kind == "builtin_interfaces/Time":
            setattr(msg, name, Time(sec=42 + index, nanosec=1000 * index))
        elif kind == "boolean":
            setattr(msg, name, True)
        elif kind == "double":
            setattr(msg, name, 0.125 * (index + 1) - 1.0)
        elif kind.startswith("uint"):
            setattr(msg, name, index + 7)
        elif kind == "string":
            setattr(msg, name, f"field-{index}")
        else:
            raise AssertionError(f"test does not know how to fill {kind} ({msg_type.__name__}.{name})")
    return msg


def _interfaces():
    from pamplate_msgs import msg, srv

    messages = [msg.ValveCommand, msg.Touchscreen, msg.PlateState, msg.Reference, msg.ControllerStatus]
    for service in (srv.PushBall, srv.PlaceBall):
        messages += [service.Request, service.Response]
    return messages


@pytest.mark.parametrize("msg_type", _interfaces(), ids=lambda t: t.__name__)
def test_round_trip(msg_type):
    original = _filled(msg_type)
    data = serialize_message(original)
    assert len(data) > 4
    decoded = deserialize_message(data, msg_type)
    assert decoded == original
    assert decoded is not original


def test_every_message_file_is_tested():
    from ros_processes import ROOT

    files = {p.stem for p in (ROOT / "src/pamplate_msgs/msg").glob("*.msg")}
    services = (ROOT / "src/pamplate_msgs/srv").glob("*.srv")
    files |= {p.stem + suffix for p in services for suffix in ("_Request", "_Response")}
    tested = {t.__name__ for t in _interfaces()}
    assert files == tested


def test_valve_constants_are_the_documented_ones():
    from pamplate_msgs.msg import ValveCommand

    assert ValveCommand.NEUTRAL_VOLTAGE == 5.0
    assert ValveCommand.MIN_VOLTAGE == 0.0 and ValveCommand.MAX_VOLTAGE == 10.0


def test_nan_survives_serialization():
    """NaN marks 'no touch' in Touchscreen; it must come through CDR as NaN."""
    from pamplate_msgs.msg import Touchscreen

    msg = Touchscreen(touching=False, x=math.nan, y=math.nan)
    decoded = deserialize_message(serialize_message(msg), Touchscreen)
    assert math.isnan(decoded.x) and math.isnan(decoded.y) and not decoded.touching


def test_topic_contract_is_importable():
    import pamplate_topics as topics

    names = [t.name for t in topics.ALL]
    assert len(names) == len(set(names))
    assert topics.TOUCHSCREEN.qos.reliability == topics.SENSOR.reliability
