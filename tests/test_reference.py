"""The reference schedule r(t)."""

from __future__ import annotations

import math

import pytest

from rip_daemon.control.reference import Step, StepSchedule


def test_paper_section_4_1_levels():
    r = StepSchedule((Step(0, math.pi / 4), Step(10, -math.pi / 4), Step(20, -math.pi / 3), Step(30, 5 * math.pi / 6)))
    assert r(5) == pytest.approx(math.pi / 4)
    assert r(15) == pytest.approx(0.0)
    assert r(25) == pytest.approx(-math.pi / 3)
    assert r(35) == pytest.approx(math.pi / 2)


def test_step_applies_on_the_tick_that_lands_on_it_despite_rounding():
    r = StepSchedule((Step(30.0, 1.0),))
    assert r(6000 * (1 / 200)) == 1.0  # 29.999999999999996 in binary floating point
    assert r(29.99) == 0.0


def test_unsorted_and_simultaneous_steps():
    r = StepSchedule((Step(5, 1.0), Step(1, 0.5), Step(5, -0.25)))
    assert r(0) == 0.0 and r(1) == 0.5 and r(5) == pytest.approx(1.25)
