"""Every robot passes the generic checks (IGM/DGM round trip, the Jacobian as the DGM's derivative, the
power balance of its dynamics), and the generated adapters and dispatch are what the generator writes."""

import numpy as np
import pytest

from pkmctl.robots import Delta, FiveBar, FiveBarDynamics, Par2, codegen, model
from tests.robots import generic

ROBOTS = [Par2(), FiveBar(), FiveBar(dynamics=FiveBarDynamics(plane="vertical")), Delta()]


@pytest.mark.parametrize("robot", ROBOTS, ids=lambda r: f"{r.kind}-{getattr(r.dynamics, 'plane', '')}")
def test_every_robot_passes_the_generic_checks(robot):
    generic.check_all(robot)


def test_the_generated_files_are_what_the_generator_writes():
    for path, text in codegen.generate().items():
        stale = f"{path.name} is stale: run python -m pkmctl.robots.codegen"
        assert path.read_text(encoding="utf-8") == text, stale


def test_the_dispatch_serves_every_robot_module_and_refuses_an_unknown_code():
    assert sorted(model.KERNELS) == sorted(cls.code for _, cls in codegen.robot_modules())
    p = Par2().packed()
    p[0] = 42.0
    X = np.empty((1, 2))
    assert model.dgm_batch(p, np.zeros((1, 2)), X)[0] == model.UNKNOWN_ROBOT
