"""Controllers: the paper's analytic cascaded baselines (batched, explicit state)."""

from .torque_generation import bicopter_motor_thrusts

__all__ = ["bicopter_motor_thrusts"]
