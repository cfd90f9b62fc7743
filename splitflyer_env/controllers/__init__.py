"""Controllers: the paper's analytic cascaded baselines (batched, explicit state).

* :mod:`.bicopter` -- the paper's bicopter law (position PID, bang-bang/deadzone attitude law,
  low-pass filter); its on-board torque generation is in the board layer, :mod:`splitflyer_env.torque_generation`;
* :mod:`.quad` -- Mellinger-style quadcopter law, decentralised over the two modules, and the
  mixer;
* :mod:`.mode` -- flight-mode detection from the take-off yaw rate;
* :mod:`.stack` -- the modules' flight software (mode detection + both laws) on a rig, running
  the laws compiled per world (:mod:`.firmware`; the numpy classes above are their reference).

Names are imported lazily. The on-board torque generation lives in the board layer
(:mod:`splitflyer_env.torque_generation`); it is re-exported here.
"""

from ..torque_generation import bicopter_motor_thrusts

_LAZY = {
    "BicopterController": ".bicopter",
    "BicopterGains": ".bicopter",
    "bang_bang_deadzone": ".bicopter",
    "QuadController": ".quad",
    "QuadGains": ".quad",
    "DecentralizedQuadController": ".quad",
    "quad_mixer": ".quad",
    "allocation_matrix": ".quad",
    "ModeDetector": ".mode",
    "FlightStack": ".stack",
    "ModuleFlightSoftware": ".stack",
}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["bicopter_motor_thrusts", *_LAZY]
