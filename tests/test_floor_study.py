"""The residual-floor study's switches (tools/studies/floor.py): each turns off what it names."""

from __future__ import annotations

import math
import random

from sim_backend.physics.plant import Plant
from sim_backend.physics.robots import get_robot
from tools.studies import floor


def test_unquantised_encoders_read_the_exact_angle_of_the_named_axes_only() -> None:
    seed = random.randrange(2**32)
    rng = random.Random(seed)
    plant = Plant(get_robot("robot2"))
    cpr = plant.robot.counts_per_rad
    plant.x[0] = rng.uniform(-50.0, 50.0)
    plant.x[2] = rng.uniform(50.0, 70.0)
    quantised = plant.encoder_counts()
    assert quantised == (math.floor(plant.x[0] * cpr), math.floor(plant.x[2] * cpr)), seed
    with floor.unquantised_encoders("R"):
        t, r = plant.encoder_counts()
        assert t == quantised[0] and r == plant.x[2] * cpr, seed
    with floor.unquantised_encoders():
        assert plant.encoder_counts() == (plant.x[0] * cpr, plant.x[2] * cpr), seed
    with floor.unquantised_encoders("TR", lambda tick: tick >= 1):
        assert plant.encoder_counts() == quantised, seed  # tick 0: quantised
        plant.ticks = 1
        assert plant.encoder_counts() == (plant.x[0] * cpr, plant.x[2] * cpr), seed
    with floor.unquantised_encoders("TR", finer=4):
        t, r = plant.encoder_counts()
        assert 0 <= plant.x[0] * cpr - t < 0.25 and 0 <= plant.x[2] * cpr - r < 0.25, seed
        assert t * 4 == int(t * 4) and r * 4 == int(r * 4), seed
    assert plant.encoder_counts() == quantised, seed  # restored on leaving


def test_switches_turn_off_the_ripple_its_feed_forward_the_integral_and_the_viscous_friction() -> None:
    robot = get_robot("robot2")
    shipped, _ = floor._config(robot, "as shipped")
    assert shipped.shaper.method == "table"
    assert shipped.axes[1].ripple_ff_nm == robot.effects.tooth_strength_nm > 0
    assert all(a.ki > 0 for a in shipped.axes)
    ripple, _ = floor._config(robot, "ripple")
    assert ripple.axes[1].ripple_ff_nm is None
    assert floor._plant(robot, "ripple", "nominal").effects.tooth_strength_nm == 0.0
    assert floor._plant(robot, "ripple-ff", "nominal").effects.tooth_strength_nm > 0
    ki, _ = floor._config(robot, "ki")
    assert all(a.ki == 0.0 for a in ki.axes) and ki.axes[1].ripple_ff_nm is not None
    slick = floor._plant(robot, "viscous", "plus20")
    assert slick.motor_t.viscous == slick.motor_r.viscous == 0.0
    assert math.isclose(slick.belts.k1, robot.belts.k1 * 1.44) and math.isclose(
        slick.belts.k2, robot.belts.k2 * 1.44
    )
