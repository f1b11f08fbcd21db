"""Identification of a bag the real graph recorded: simulator, controller, reference and
recorder in lock-step, running config/experiments.yaml's ``identify_mismatch`` (the ball
held at the centre) or ``identify_plate_mismatch`` (no ball, the plate held level:
controller ``mode: plate``, simulator ``ball: false``), both on simulated valves slower than
plant.yaml's, x's 20 % stronger and y's 10 % weaker, then ``identify`` on the bag. (The plate bag's
estimates combined with a ball bag's: tests/test_identification.py, on the batch simulator.)

The simulator node has no level offset and no randomised delay; its gyro bias is
simulator.yaml's (0.0017, -0.0017) rad/s, its noise seed fixed. Simulated time: a busy machine makes the run
slower, not different.
"""

from __future__ import annotations

import pytest
import yaml
from pamplate_bringup.identify import main as identify_main
from pamplate_sim.plant import load_plant_params
from ros_processes import CONFIG, run_launch

DURATION = 8.0  # [s] simulated
SEED = 3  # the simulator's sensor noise


@pytest.mark.parametrize("scenario", ["identify_mismatch", "identify_plate_mismatch"])
def test_identify_finds_the_simulated_valve_from_a_recorded_bag(ros_node, tmp_path, scenario):
    scenarios = yaml.safe_load((CONFIG / "experiments.yaml").read_text())["scenarios"]
    simulator = scenarios[scenario]["parameters"]["simulator"]
    ball = simulator.get("ball", True)
    truth = {k.removeprefix("plant."): v for k, v in simulator.items() if k.startswith("plant.")}
    run, log = tmp_path / "run", tmp_path / "launch.log"
    # A fixed noise seed: in lock-step the run is then the same on any machine, and the
    # estimates with it (a fresh seed put the y gyro bias 1.3e-4 rad/s off, 3.5 of its std, once on CI).
    code = run_launch(ros_node, log, DURATION, "--scenario", scenario, "--duration", str(DURATION),
                      "--set", f"simulator:seed={SEED}", "--record", str(run), "--no-report")
    assert code == 0, log.read_text()[-5000:]
    out = tmp_path / "identified"
    assert identify_main([str(run / "bag"), "--out", str(out), "--plant", str(CONFIG / "plant.yaml")]) == 0
    plant = yaml.safe_load((out / "plant.yaml").read_text())["/**"]["ros__parameters"]["plant"]
    report = (out / "identification.md").read_text()  # the fits, to trace a failure (one run gave 9237 Pa/V)
    for name in ("valve_gain_x", "valve_gain_y"):  # unlike valves: each its own
        assert plant[name] == pytest.approx(truth[name], rel=0.05), report
    assert plant["valve_time_constant"] == pytest.approx(truth["valve_time_constant"], rel=0.05)
    identified = yaml.safe_load((out / "identified.yaml").read_text())
    assert identified["x"]["gyro_bias"]["value"] == pytest.approx(-0.0017, abs=1e-4)  # angular_velocity.y
    assert identified["y"]["gyro_bias"]["value"] == pytest.approx(0.0017, abs=1e-4)  # angular_velocity.x
    for axis in ("x", "y"):
        # the node applies a command from the instant it arrives: in lock-step, within a period
        assert 0.0 <= identified[axis]["delay"]["value"] < 0.006
        if not ball:  # no touch in the bag: no ball quantities
            assert "rolling_gain" not in identified[axis] and "level_offset" not in identified[axis]
            continue
        assert abs(identified[axis]["level_offset"]["value"]) < 5e-4
        # the least precise estimate: 7.05 to 7.28 where measured (docs/identification.md)
        assert identified[axis]["rolling_gain"]["value"] == pytest.approx(5 / 7 * 9.81, rel=0.05)
    nominal = load_plant_params(CONFIG / "plant.yaml")
    # the test can tell them apart: from plant.yaml, and one valve from the other
    for name in ("valve_gain_x", "valve_gain_y"):
        assert getattr(nominal, name) != pytest.approx(truth[name], rel=0.05)
    assert truth["valve_gain_x"] != pytest.approx(truth["valve_gain_y"], rel=0.1)
