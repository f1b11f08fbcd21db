"""The launcher's own node: watches the graph come up and carries out scenario events.

Each event is done through the public interfaces only (the simulator's services, a
node's parameter services) and announced on ``experiment/event`` so that the bag
says what happened when.
"""

from __future__ import annotations

import pamplate_topics
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

from pamplate_bringup.scenario import Event

SERVICE_WAIT = 10.0  # [s] for a service to appear before an event counts as failed


class Pending:
    """An event in flight: the future of its request and how to judge the answer."""

    def __init__(self, event: Event, future, judge):
        self.event = event
        self.future = future
        self.judge = judge

    def result(self) -> str | None:
        """None while waiting; '' when done fine; the reason when it failed."""
        if not self.future.done():
            return None
        if self.future.exception() is not None:
            return f"{self.future.exception()}"
        return self.judge(self.future.result())


def _service_answer(response) -> str:
    return "" if response.success else (response.message or "refused")


def _parameters_answer(response) -> str:
    reasons = [r.reason or "rejected" for r in response.results if not r.successful]
    return "; ".join(reasons)


class ScenarioRunner(Node):
    def __init__(self, context, use_sim_time: bool = False):
        super().__init__("launcher", context=context,
                         parameter_overrides=[Parameter("use_sim_time", value=use_sim_time)])
        topic = pamplate_topics.EXPERIMENT_EVENT
        self.events = self.create_publisher(topic.type, topic.name, topic.qos)
        self._sim_clients = {}
        self._parameter_clients = {}
        self.controller_mode: int | None = None
        self.controller_message = ""
        status = pamplate_topics.CONTROLLER_STATUS
        self._status = self.create_subscription(status.type, status.name, self._on_status, status.qos)

    def _on_status(self, msg) -> None:
        self.controller_mode = msg.mode
        self.controller_message = msg.message

    def stop_watching_status(self) -> None:
        """After start-up: 200 status messages a second are CPU the experiment needs."""
        if self._status is not None:
            self.destroy_subscription(self._status)
            self._status = None

    @property
    def controller_active(self) -> bool:
        return self.controller_mode == pamplate_topics.CONTROLLER_STATUS.type.MODE_ACTIVE

    def missing_nodes(self, names) -> list[str]:
        up = set(self.get_node_names())
        return [name for name in names if name not in up]

    def unrecorded_topics(self, recorder: str = "recorder") -> list[str]:
        """Contract topics that have a publisher but no subscription by the recorder yet."""
        namespace = self.get_namespace()
        try:
            recorded = {name for name, _ in self.get_subscriber_names_and_types_by_node(recorder, namespace)}
        except Exception:  # the recorder is not on the graph (yet)
            recorded = set()
        missing = []
        for topic in pamplate_topics.ALL:
            name = self.resolve_topic_name(topic.name)
            if self.get_publishers_info_by_topic(name) and name not in recorded:
                missing.append(name)
        return missing

    def _client(self, name: str, srv_type):
        if name not in self._sim_clients:
            self._sim_clients[name] = self.create_client(srv_type, name)
        return self._sim_clients[name]

    def set_parameters(self, node: str, values: dict):
        """The future of setting ``values`` on ``node`` (RuntimeError if it has no parameter services)."""
        if node not in self._parameter_clients:
            self._parameter_clients[node] = AsyncParameterClient(self, node)
        client = self._parameter_clients[node]
        if not client.wait_for_services(SERVICE_WAIT):
            raise RuntimeError(f"node {node!r} offers no parameter services")
        return client.set_parameters([Parameter(k, value=v) for k, v in values.items()])

    def fire(self, event: Event) -> Pending:
        self._announce(event)
        if event.kind == "set_parameters":
            future = self.set_parameters(event.arguments["node"], event.arguments["parameters"])
            return Pending(event, future, _parameters_answer)
        name, srv_type = {
            "place_ball": pamplate_topics.SIM_PLACE_BALL,
            "push": pamplate_topics.SIM_PUSH,
            "reset": pamplate_topics.SIM_RESET,
        }[event.kind]
        client = self._client(name, srv_type)
        if not client.wait_for_service(SERVICE_WAIT):
            raise RuntimeError(f"service {name} is not available")
        request = srv_type.Request()
        for key, value in event.arguments.items():
            setattr(request, key, float(value))
        return Pending(event, client.call_async(request), _service_answer)

    def _announce(self, event: Event) -> None:
        arguments = dict(event.arguments)
        if event.kind == "set_parameters":
            arguments = {f"{arguments['node']}.{k}": v for k, v in arguments["parameters"].items()}
        self.announce(event.kind, event.describe(), arguments)

    def announce(self, kind: str, message: str, arguments: dict | None = None) -> None:
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        status = DiagnosticStatus(level=DiagnosticStatus.OK, name=kind, message=message, hardware_id="launcher")
        status.values = [KeyValue(key=str(k), value=str(v)) for k, v in (arguments or {}).items()]
        msg.status = [status]
        self.events.publish(msg)
