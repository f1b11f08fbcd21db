"""The firmware rig's pacing (tests/firmware_pacing.py, no ROS): when simulated time may go on."""

from __future__ import annotations

import numpy as np
import pytest
from firmware_pacing import CONTROLLER, DELIVERY, REFERENCE, Pacing, balance

PERIOD = 0.005


def answered(pacing, stamp, sequence):
    pacing.command_published(stamp, sequence)
    pacing.command_on_wire(sequence)


def test_nothing_is_waited_for_until_the_controller_has_shown_its_period():
    pacing = Pacing(timeout=10.0)
    assert pacing.blocked(1.0) is None and not pacing.lockstep  # the graph starting: time runs free
    answered(pacing, 1.000, 0)
    assert pacing.blocked(1.005) is None
    answered(pacing, 1.005, 1)
    assert pacing.lockstep
    assert pacing.blocked(1.0075) is None
    assert pacing.blocked(1.010) == CONTROLLER  # its next period is due


def test_a_period_goes_on_only_once_its_command_reached_the_wire():
    pacing = Pacing(timeout=10.0)
    answered(pacing, 1.000, 0)
    answered(pacing, 1.005, 1)
    pacing.command_published(1.010, 2)
    assert pacing.blocked(1.010) == CONTROLLER  # published, not yet written to the firmware
    pacing.command_on_wire(2)
    assert pacing.blocked(1.010) is None
    pacing.command_on_wire(3)  # the frame may come before the topic's message
    assert pacing.blocked(1.015) == CONTROLLER
    pacing.command_published(1.015, 3)
    assert pacing.blocked(1.015) is None
    pacing.command_on_wire(0)  # a driver neutral (sequence 0): no answer
    assert pacing.blocked(1.020) == CONTROLLER
    assert pacing.answers == 4


def test_a_superseded_command_is_forgotten_and_a_stall_is_counted():
    pacing = Pacing(timeout=10.0)
    answered(pacing, 1.000, 0)
    answered(pacing, 1.005, 1)
    pacing.command_published(1.010, 2)
    pacing.command_published(1.015, 3)
    pacing.command_on_wire(3)  # 2 never left the driver's slot
    pacing.command_on_wire(2)
    assert pacing.answers == 3
    assert pacing.blocked(1.025) == CONTROLLER  # (10 ms since the last answer: the period looks 10 ms)
    pacing.going_on(1.020)
    assert pacing.unanswered == 0
    pacing.give_up(CONTROLLER, 1.025)
    pacing.going_on(1.025)
    assert pacing.unanswered == 1
    pacing.going_on(1.035)  # on without waiting
    assert pacing.unanswered == 2
    assert pacing.stalls == 1 and pacing.blocked(1.025) is None and pacing.blocked(1.035) == CONTROLLER


def test_a_set_point_due_is_waited_for():
    pacing = Pacing(timeout=10.0)
    pacing.reference_published(1.00)
    pacing.reference_published(1.01)
    assert pacing.blocked(1.015) is None
    assert pacing.blocked(1.020) == REFERENCE
    pacing.give_up(REFERENCE, 1.020)
    assert pacing.references_late == 1 and pacing.blocked(1.020) is None
    assert pacing.limit(REFERENCE) < pacing.limit(CONTROLLER)


def test_a_period_learnt_from_a_double_fire_is_unlearnt_by_the_next_set_points():
    pacing = Pacing(timeout=10.0)
    pacing.reference_published(1.545)  # the timer fired at two ticks in a row at start-up,
    pacing.reference_published(1.550)  # then every 10 ms (the trace of the 0.09 x real-time run)
    assert pacing.blocked(1.555) == REFERENCE
    pacing.give_up(REFERENCE, 1.555)
    late = 1
    for tick in range(312, 360):  # t = 1.560 ... 1.795 s in 5 ms steps
        t = tick * PERIOD
        if tick % 2 == 0:
            pacing.reference_published(t)
        if pacing.blocked(t) == REFERENCE:
            pacing.give_up(REFERENCE, t)
            late += 1
    assert pacing.reference.period == pytest.approx(0.010)
    assert pacing.references_late == late <= 2


def test_samples_written_are_awaited_until_the_driver_published_them():
    pacing = Pacing(timeout=10.0)
    pacing.written(500, 500, 600)  # before the driver publishes anything: not awaited
    assert pacing.undelivered == 0
    pacing.published(500, 500, 600)
    for sample in ((501, 500, 600), (502, 500, 600), (503, 500, 600)):
        pacing.written(*sample)
    assert pacing.undelivered == 3
    pacing.published(502, 500, 600)  # the one before it was lost
    assert pacing.undelivered == 1
    pacing.published(999, 1, 1)  # not one of ours
    assert pacing.undelivered == 1
    pacing.give_up(DELIVERY, 1.0)
    assert pacing.undelivered == 0 and pacing.deliveries_late == 1


def test_balance_is_judged_from_the_distances():
    step = 0.005
    d = np.concatenate([np.linspace(0.036, 0.006, 100), np.full(300, 0.001)])
    result = balance(d, step, tail=1.0)
    assert result["largest distance from the centre [mm]"] == pytest.approx(36.0)
    assert result["settling to 5 mm (last time outside) [s]"] == pytest.approx(100 * step)
    assert result["distance over the last 1 s, RMS [mm]"] == pytest.approx(1.0)
    assert result["distance at the end [mm]"] == pytest.approx(1.0)
