"""The topic contract of the pamplate graph: names, types and QoS.

The simulator and the hardware driver publish and subscribe exactly these, so
either can stand in for the other; the controller, the reference node and the
recorder use the same table. Names are relative, so a namespace (``--ros-args -r
__ns:=/rig2``) moves a whole graph.
"""

from dataclasses import dataclass

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu
from std_srvs.srv import Trigger

from pamplate_msgs.msg import (
    ControllerStatus,
    PlateState,
    Reference,
    Touchscreen,
    ValveCommand,
)
from pamplate_msgs.srv import PlaceBall, PushBall

#: Commands, set-points, estimates: every sample matters to the recorder.
RELIABLE = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

#: Sensor streams: best effort, newest first (REP-2003 sensor data profile).
SENSOR = qos_profile_sensor_data


@dataclass(frozen=True)
class Topic:
    name: str
    type: type
    qos: QoSProfile


TOUCHSCREEN = Topic("touchscreen", Touchscreen, SENSOR)
IMU = Topic("imu", Imu, SENSOR)
VALVE_COMMAND = Topic("valve_command", ValveCommand, RELIABLE)
REFERENCE = Topic("reference", Reference, RELIABLE)
STATE_ESTIMATE = Topic("state/estimate", PlateState, RELIABLE)
STATE_TRUE = Topic("state/true", PlateState, RELIABLE)
CONTROLLER_STATUS = Topic("controller/status", ControllerStatus, RELIABLE)
DIAGNOSTICS = Topic("/diagnostics", DiagnosticArray, RELIABLE)
CLOCK = Topic("/clock", Clock, RELIABLE)
#: What the launcher did to the experiment (place the ball, push it, change a parameter):
#: one status per event, name = the kind, values = its arguments, stamp = when.
EXPERIMENT_EVENT = Topic("experiment/event", DiagnosticArray, RELIABLE)

#: Everything an experiment records.
ALL = (
    TOUCHSCREEN,
    IMU,
    VALVE_COMMAND,
    REFERENCE,
    STATE_ESTIMATE,
    STATE_TRUE,
    CONTROLLER_STATUS,
    DIAGNOSTICS,
    EXPERIMENT_EVENT,
)

#: Services of the simulator (the hardware has no such hand of God).
SIM_PUSH = ("sim/push", PushBall)
SIM_PLACE_BALL = ("sim/place_ball", PlaceBall)
SIM_RESET = ("sim/reset", Trigger)

#: Frame of the plate (x along the width w, y along the length l, z up).
PLATE_FRAME = "plate"
#: Frame of the MPU6050 on the plate frame, aligned with the plate frame.
IMU_FRAME = "imu"
