"""The controller tests' fixture configuration is the one the tools derive for Robot 1."""

import math

from controller_fixture import base_dict

from sim_backend.physics.robots import ROBOT1
from tools.runners.standard import base_config


def test_fixture_matches_the_robot1_configuration():
    derived, fixture = base_config(ROBOT1), base_dict()
    assert derived.keys() == fixture.keys()
    for section in ("loop", "smoother"):
        assert derived[section] == fixture[section]
    for axis, values in derived["axis"].items():
        for key, v in values.items():
            assert math.isclose(v, fixture["axis"][axis][key], rel_tol=1e-12), (axis, key)
