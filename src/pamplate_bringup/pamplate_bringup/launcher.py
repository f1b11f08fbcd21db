"""``launch``: start the whole pamplate graph, run a scenario, record it, report it.

    launch                                   # simulator + reference + controller, until Ctrl-C
    launch --scenario demo --record          # the README's demo: bag and report in runs/<time>/
    launch --hardware --port /dev/ttyACM0 --reference circle --duration 60 --record
    launch --lockstep --scenario demo --record   # simulated time in lock-step: a busy machine only slows it
    launch --scenario demo --randomize-plant 7 --record  # on a randomised plant (also: scenario random_plant)

Nodes run as separate processes exactly like ``ros2 run`` (ament index prefix +
``lib/<package>/<executable> --ros-args --params-file ...``). If one dies the others
are stopped and the exit code is non-zero; Ctrl-C and SIGTERM stop them in order.
"""

from __future__ import annotations

import argparse
import array
import math
import os
import signal
import sys
import tempfile
import time
import traceback
from datetime import datetime
from pathlib import Path

import rclpy
import yaml
from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.signals import SignalHandlerOptions

from pamplate_bringup import cores, experiment_config, graph
from pamplate_bringup.experiment_config import runs_dir
from pamplate_bringup.experiment_data import START_EVENT, STOP_EVENT
from pamplate_bringup.graph import SIMULATOR, lockstep_parameters
from pamplate_bringup.processes import Supervisor, describe_exit, executable, node_environment
from pamplate_bringup.recorder_node import RECORDING_FAILED
from pamplate_bringup.scenario import Scenario, ScenarioError, load_scenarios
from pamplate_bringup.scenario_runner import ScenarioRunner

SETTLE = 1.0             # [s] the graph must look complete this long before t = 0
SIM_PAUSED = "paused"    # the simulator's parameter: the launcher starts it paused
SIM_RANDOMIZE_SEED = "randomize_seed"
POLL = 0.02              # [s]


class RunFailed(Exception):
    """The run could not go on; the message says which node or event and why."""


class BadParameters(RunFailed):
    """A node refused its parameters (it exits 2) or runs without a value it was given: exit 2."""


def unapplied_overrides(node: str, expected: dict[str, object], got: dict[str, object]) -> list[str]:
    """What of ``expected`` (name -> value given) the node does not have in ``got``, one line
    each. rcl keeps a params file's integer when a later file gives a real number under the
    same key: the node then runs on the old value without a word."""
    problems = []
    for name, value in expected.items():
        have = got.get(name)
        have = list(have) if isinstance(have, (tuple, array.array)) else have
        if have == value and type(have) is type(value):
            continue
        hint = ""
        # round(inf) raises: an infinite override gets no integer to suggest
        if isinstance(value, float) and math.isfinite(value) and isinstance(have, int) and not isinstance(have, bool):
            hint = f"; it is an integer parameter: write {name}={round(value)}"
        elif isinstance(value, int) and isinstance(have, float):
            hint = f"; it is a real-valued parameter: write {name}={float(value)}"
        problems.append(f"{node}:{name}={value!r} did not take effect (the node has {have!r}){hint}")
    return problems


def default_config_dir() -> Path:
    return Path(get_package_share_directory("pamplate_bringup")) / "config"


def default_run_dir(label: str) -> Path:
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    return runs_dir() / (f"{stamp}-{label}" if label else stamp)


def _assignment(text: str) -> tuple[str, str, object]:
    """``node:name=value`` (value read as YAML) -> (node, name, value)."""
    node, sep, rest = text.partition(":")
    name, eq, value = rest.partition("=")
    if not (sep and eq and node and name):
        raise argparse.ArgumentTypeError(f"expected NODE:PARAMETER=VALUE, got {text!r}")
    return node, name, yaml.safe_load(value)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="launch", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--sim", dest="mode", action="store_const", const="sim", help="simulated plant (default)")
    mode.add_argument("--hardware", dest="mode", action="store_const", const="hardware",
                      help="the rig through the Arduino driver")
    p.add_argument("--port", help="serial port of the Arduino (with --hardware), e.g. /dev/ttyACM0")
    p.add_argument("--scenario", help="scenario name from the experiments file (events, parameters, duration)")
    p.add_argument("--experiments", type=Path, help="experiments file (default: config/experiments.yaml)")
    p.add_argument("--reference", metavar="TRAJECTORY",
                   help=f"the reference node's {graph.TRAJECTORY_PARAMETER} (center, circle, figure8, square, ...)")
    p.add_argument("--set", dest="assignments", metavar="NODE:PARAM=VALUE", action="append", default=[],
                   type=_assignment, help="override a node parameter, e.g. reference:circle.radius=0.08 (repeatable)")
    p.add_argument("--duration", type=float, help="[s] stop after this long (from when the graph is up)")
    p.add_argument("--randomize-plant", type=int, metavar="SEED",
                   help="simulate a plant drawn with this seed around plant.yaml (the simulator's "
                        f"{SIM_RANDOMIZE_SEED}: every parameter within +-20 %%, every effect on); the report names it")
    p.add_argument("--lockstep", action="store_true",
                   help="simulated time in lock-step with the controller: the simulator advances one control "
                        "period at a time, once the controller answered it; every node (and --duration, the "
                        "scenario's times, the bag) on simulated time. A busy machine makes the run slower, "
                        "never different")
    p.add_argument("--record", nargs="?", const="", metavar="DIR", type=str,
                   help="record a bag (and write the report) in DIR (default: runs/<date-time>[-scenario])")
    p.add_argument("--no-report", action="store_true", help="with --record: do not write the report")
    p.add_argument("--config-dir", type=Path, help="directory of the YAML files (default: the installed config)")
    p.add_argument("--startup-timeout", type=float, default=60.0,
                   help="[s] for every node to come up (and, simulated, the controller to be active)")
    p.add_argument("--stop-timeout", type=float, default=10.0,
                   help="[s] each node gets this long to stop on SIGINT before it is killed")
    return p


def build_scenario(args, config_dir: Path) -> Scenario:
    if args.scenario:
        path = args.experiments or config_dir / "experiments.yaml"
        scenarios = load_scenarios(path)
        if args.scenario not in scenarios:
            raise ScenarioError(f"{path}: no scenario {args.scenario!r}; there are {list(scenarios)}")
        base = scenarios[args.scenario]
    else:
        base = Scenario(name="")
    parameters = {node: dict(values) for node, values in base.parameters.items()}
    if args.reference:
        parameters.setdefault("reference", {})[graph.TRAJECTORY_PARAMETER] = args.reference
    for node, name, value in args.assignments:
        parameters.setdefault(node, {})[name] = value
    mode = args.mode or base.mode
    if args.randomize_plant is not None:
        if mode != "sim" or args.randomize_plant < 0:
            raise ScenarioError("--randomize-plant needs the simulator and a seed >= 0")
        parameters.setdefault(SIMULATOR, {})[SIM_RANDOMIZE_SEED] = args.randomize_plant
    if args.lockstep:
        if mode != "sim":
            raise ScenarioError("--lockstep needs the simulator (the rig runs in real time)")
        parameters = lockstep_parameters(parameters, config_dir, record=args.record is not None)
    duration = args.duration if args.duration is not None else base.duration
    if duration is not None and duration <= 0:
        raise ScenarioError(f"--duration must be > 0 s, got {duration}")
    return Scenario(base.name, base.description, mode, duration, parameters, base.events)


class Launch:
    """One run of the graph: start, wait until up, events, stop in order."""

    def __init__(self, nodes: list[graph.NodeSpec], config_dir: Path, overrides_dir: Path, scenario: Scenario,
                 supervisor: Supervisor, env: dict[str, str], startup_timeout: float = 60.0,
                 sim_time: bool = False):
        self.nodes = nodes
        self.sim_time = sim_time  # the run's clock (--duration, event times) is /clock
        self.startup_timeout = startup_timeout
        self.config_dir = config_dir
        self.overrides_dir = overrides_dir
        for spec in nodes:
            spec.write_overrides(overrides_dir)
        self.scenario = scenario
        self.supervisor = supervisor
        self.env = env
        self.stop_requested: str | None = None
        self.recording_failed = False

    def commands(self) -> dict[str, list[str]]:
        return {spec.name: [str(executable(spec.package, spec.executable)),
                            *spec.ros_arguments(self.config_dir, self.overrides_dir)]
                for spec in self.nodes}

    def request_stop(self, signum, _frame) -> None:
        if self.stop_requested:  # a second Ctrl-C: no more waiting
            self.supervisor.say("second signal: killing every node now")
            self.supervisor.kill_all()
        self.stop_requested = signal.Signals(signum).name

    def _check_alive(self) -> None:
        for process in self.supervisor.exited():
            if process.name == "recorder" and process.poll() == RECORDING_FAILED:
                # Disk full or an I/O error: the bag is closed with what it has; the rig
                # (and the experiment) goes on, and the run ends with exit 1.
                if not self.recording_failed:
                    process.finish()
                    self.recording_failed = True
                    self.supervisor.say("the recorder stopped recording (see its last output); the rig goes on")
                continue
            process.finish()
            last = "\n".join(f"    {line}" for line in process.tail)
            refused = BadParameters if process.poll() == 2 else RunFailed  # node_runtime.run: a bad parameter
            raise refused(f"node {process.name} died ({describe_exit(process.poll())}); its last output:\n{last}")

    def _wait(self, executor, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end and not self.stop_requested:
            executor.spin_once(timeout_sec=POLL)
            self._check_alive()

    def run(self) -> None:
        context = rclpy.Context()
        rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
        runner = None
        try:
            runner = ScenarioRunner(context, use_sim_time=self.sim_time)
            executor = SingleThreadedExecutor(context=context)
            executor.add_node(runner)
            deadline = time.monotonic() + self.startup_timeout
            for name, command in self.commands().items():
                self.supervisor.start(name, command, self.env)
                # One at a time: on a small machine the controller's first seconds are not
                # spent competing with the other nodes' start-up. In lock-step nothing can
                # disturb the loop (simulated time waits for the controller): all at once.
                while not self.sim_time and runner.missing_nodes([name]) and not self.stop_requested:
                    if time.monotonic() > deadline:
                        raise RunFailed(f"{name} did not appear on the graph within {self.startup_timeout:g} s")
                    self._wait(executor, 0.05)
            self._check_overrides(runner, executor, deadline)
            self._wait_until_up(runner, executor)
            if not self.stop_requested:
                self._run_events(runner, executor)
                runner.announce(STOP_EVENT, "experiment over: stopping the nodes")
        finally:
            if runner is not None:
                runner.destroy_node()
            rclpy.try_shutdown(context=context)

    def _check_overrides(self, runner, executor, deadline: float) -> None:
        """Ask every node for the values it was given (``--set``, ``--reference``, the scenario)."""
        for spec in self.nodes:
            if not spec.parameters or self.stop_requested:
                continue
            names = list(spec.parameters)
            client = AsyncParameterClient(runner, spec.name)
            # In steps: a node that joined the graph and then refused its parameters (exit 2)
            # is named as that, not waited for until the deadline.
            while not client.services_are_ready() and not self.stop_requested:
                if time.monotonic() > deadline:
                    raise RunFailed(f"{spec.name} offers no parameter services")
                self._wait(executor, POLL)
            future = client.get_parameters(names)
            while not future.done() and not self.stop_requested:
                if time.monotonic() > deadline:
                    raise RunFailed(f"{spec.name} did not answer get_parameters within {self.startup_timeout:g} s")
                self._wait(executor, POLL)
            if future.done():
                got = dict(zip(names, (parameter_value_to_python(v) for v in future.result().values), strict=True))
                problems = unapplied_overrides(spec.name, dict(spec.parameters), got)
                if problems:
                    raise BadParameters("; ".join(problems))

    def _wait_until_up(self, runner, executor) -> None:
        names = [spec.name for spec in self.nodes]
        deadline = time.monotonic() + self.startup_timeout
        complete_since = None
        resumed = None  # the future of un-pausing the simulator
        while not self.stop_requested:
            self._wait(executor, 0.1)
            missing = runner.missing_nodes(names)
            if not missing and "recorder" in names:
                missing = [f"recorder subscription to {t}" for t in runner.unrecorded_topics()]
            if not missing and self.scenario.mode == "sim":
                # The simulator starts paused: discovery and the recorder's subscriptions
                # are done before the ball needs balancing (a plant process stalled by
                # them for 0.1-0.4 s lost it; docs/control.md, fail-safe).
                if resumed is None:
                    resumed = runner.set_parameters(SIMULATOR, {SIM_PAUSED: False})
                if not resumed.done():
                    missing = ["simulator running"]
                elif resumed.exception() is not None or not resumed.result().results[0].successful:
                    raise RunFailed(f"could not resume the simulator: {resumed.exception() or resumed.result()}")
            # The controller is on the graph before its design is done (seconds on a busy
            # machine): it runs once it says so. The simulated ball lies on the plate from the
            # start: there, wait for the closed loop.
            if not missing and "controller" in names:
                if runner.controller_mode is None:
                    missing = ["controller status (none received: still designing?)"]
                elif self.scenario.mode == "sim" and not runner.controller_active:
                    missing = [f"controller status ACTIVE (last status: {runner.controller_message!r})"]
            now = time.monotonic()
            if missing:
                complete_since = None
                if now > deadline:
                    raise RunFailed(f"not up after {self.startup_timeout:g} s: {', '.join(missing)}")
                continue
            complete_since = complete_since or now
            if now - complete_since >= SETTLE:
                self.supervisor.say(f"graph is up: {', '.join(names)}")
                runner.announce(START_EVENT, f"graph up, scenario {self.scenario.name or '(none)'}")
                runner.stop_watching_status()
                return

    def _run_events(self, runner, executor) -> None:
        now = (lambda: runner.get_clock().now().nanoseconds * 1e-9) if self.sim_time else time.monotonic
        start = now()
        pending = []
        events = list(self.scenario.events)
        duration = self.scenario.duration
        while not self.stop_requested:
            elapsed = now() - start
            # Events first: on /clock a busy launcher may see time jump past an event and the
            # end at once; an event is due before the end, so it still happens (late, and said).
            if duration is not None and elapsed >= duration and not events:
                self.supervisor.say(f"{duration:g} s done")
                return
            while events and events[0].at <= elapsed:
                event = events.pop(0)
                self.supervisor.say(f"t = {elapsed:5.2f} s: {event.describe()}")
                try:
                    pending.append(runner.fire(event))
                except RuntimeError as error:
                    raise RunFailed(f"event {event.describe()} failed: {error}") from None
            for item in list(pending):
                outcome = item.result()
                if outcome is None:
                    continue
                pending.remove(item)
                if outcome:
                    raise RunFailed(f"event {item.event.describe()} failed: {outcome}")
            self._wait(executor, POLL)


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    try:
        config_dir = args.config_dir or default_config_dir()
        scenario = build_scenario(args, config_dir)
        run_dir = None
        if args.record is not None:
            run_dir = Path(args.record) if args.record else default_run_dir(scenario.name)
            if run_dir.exists() and any(run_dir.iterdir()):
                raise ScenarioError(f"{run_dir} exists and is not empty; choose another --record directory")
            (run_dir / "logs").mkdir(parents=True, exist_ok=True)
        parameters = dict(scenario.parameters)
        if scenario.mode == "sim":  # resumed by Launch once every node is up
            parameters[SIMULATOR] = {**parameters.get(SIMULATOR, {}), SIM_PAUSED: True}
        nodes = graph.nodes(scenario.mode, port=args.port, parameters=parameters,
                            record=run_dir / "bag" if run_dir else None,
                            experiment_config=run_dir / "experiment.yaml" if run_dir else None)
    except (ScenarioError, ValueError, PackageNotFoundError, OSError) as error:
        print(f"launch: {error}", file=sys.stderr)
        return 2
    too_few = cores.core_warning(cores.running_rigs() + 1, len(os.sched_getaffinity(0)))
    if too_few:
        print(f"launch: warning: {too_few}", file=sys.stderr)
    with tempfile.TemporaryDirectory(prefix="pamplate-launch-") as scratch:
        overrides_dir = run_dir / "parameters" if run_dir else Path(scratch)
        return run(args, argv, nodes, config_dir, overrides_dir, scenario, run_dir)


def run(args, argv, nodes, config_dir: Path, overrides_dir: Path, scenario: Scenario, run_dir: Path | None) -> int:
    supervisor = Supervisor(log_dir=run_dir / "logs" if run_dir else None, stop_timeout=args.stop_timeout)
    launch = Launch(nodes, config_dir, overrides_dir, scenario, supervisor, node_environment(os.environ),
                    args.startup_timeout, sim_time=args.lockstep)
    if run_dir:
        record = experiment_config.experiment_record(nodes, launch.commands(), config_dir, overrides_dir, scenario,
                                                     [Path(sys.argv[0]).name, *(argv or sys.argv[1:])])
        (run_dir / "experiment.yaml").write_text(experiment_config.dump(record))
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, launch.request_stop)
    failure, code = None, 1
    try:
        launch.run()
    except BadParameters as error:
        failure, code = str(error), 2
    except RunFailed as error:
        failure = str(error)
    except Exception as error:  # noqa: BLE001 - whatever it was, the nodes must still be stopped
        traceback.print_exc()
        failure = f"launcher error: {error!r}"
    finally:
        if launch.stop_requested:
            supervisor.say(f"{launch.stop_requested}: stopping")
        results = supervisor.stop([spec.name for spec in graph.stop_order(nodes)])
    unclean = [r for r in results if r.killed or r.code != 0]
    if launch.recording_failed and not failure:
        failure = "the recorder stopped recording before the end (disk full?): the bag holds what came before"
    elif unclean and not failure:
        failure = "did not stop cleanly: " + ", ".join(
            f"{r.name} ({'killed' if r.killed else describe_exit(r.code)})" for r in unclean)
    if run_dir and (run_dir / "bag").is_dir():
        finish_recording(run_dir / "bag", run_dir / "report", supervisor, write_report=not args.no_report)
    if failure:
        supervisor.say(f"FAILED: {failure}")
        return code
    return 0


def finish_recording(bag: Path, out: Path, supervisor: Supervisor, write_report: bool) -> None:
    """Report on the bag (even of a failed run: it shows what went wrong) and say where both are."""
    from pamplate_bringup import report

    try:
        written = report.write_report(bag, out) if write_report else None
    except report.ReportError as error:
        supervisor.say(f"no report: {error}")
        written = None
    supervisor.say(f"bag:    {bag}")
    if written:
        supervisor.say(f"report: {written.markdown}")
        supervisor.say(f"        {written.json}; figures in {written.figures}")


if __name__ == "__main__":
    sys.exit(main())
