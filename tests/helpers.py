"""Shared test helpers: small scenarios and direct access to the compiled loop."""

import numpy as np

from pkmctl.loop import prepare, run_compiled
from pkmctl.observers import TrueVelocity
from pkmctl.scenario import RobotConfig, Scenario, SensorConfig

EXACT_MODEL_ROBOT = RobotConfig(M_tp=0.0, M_forearm=0.0)
"""A Par2 whose true dynamics are exactly the Dual Mode model (no plate mass)."""


def run_with_nominal(scenario: Scenario, a_nom: np.ndarray):
    """Run ``scenario`` with the DM controller's nominal parameters replaced by ``a_nom``."""
    parts = prepare(scenario)
    parts["controller"] = scenario.controller.build(
        parts["robot"], scenario.simulation.Ts, scenario.robot.gear_ratio, a_nom=a_nom)
    return parts, run_compiled(scenario, parts)


def ideal_scenario(**sections) -> Scenario:
    """Exact-model robot, ideal sensor, oracle velocity; other sections as given."""
    base = {"robot": EXACT_MODEL_ROBOT, "sensor": SensorConfig(quantize=False),
            "observer": TrueVelocity()}
    return Scenario(**{**base, **sections})
