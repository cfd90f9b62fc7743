"""Regenerate ``paper_reference.json``: a few state samples of fixed trajectories of the paper model.

The committed JSON was computed on the code *before* the rotor-effect machinery existed
(commit a4c7e41); tests/test_rotor_effects.py checks that today's default (paper) model still
reproduces it bit for bit. The ``sim_kwargs`` of the open-loop runs (added later, default empty)
let the tests switch effects on for negative controls. The ``quad_flight_*`` entries were
regenerated when the quadcopter baseline was compiled (controllers/firmware.py): a controller
rounding change, not physics (at most 1e-14 m in position, 3e-14 rad in xi from the a4c7e41
values); every other entry is still the a4c7e41 one, bit for bit. They were regenerated once more when
the quadcopter's mixer inverse stopped depending on the CPU (controllers.quad.mixer_inverse: Gauss-Jordan
in plain floats instead of np.linalg.inv, whose OpenBLAS kernels gave 1 ulp apart on Haswell- and
SkylakeX-kernel machines): at most 9e-15 m in position, 3.5e-14 rad in xi. And once more when the
simulator's Python-side sin / cos / arctan2 (the ellipse, the boards' yaw) moved to splitflyer_env.libm
(the C library's floats on every CPU; numpy's AVX-512 loops round differently): the previous values had
been made on an AVX-512 machine; these on one without, where numpy already gave libm's floats. Run: ``PYTHONPATH=$PWD python tests/data/make_paper_reference.py``.
"""

from __future__ import annotations

import json
import pathlib

import numpy as np

from splitflyer_env import BicopterParams, QuadParams, Simulator
from splitflyer_env.experiments.scenarios import bicopter_flight, quad_flight
from splitflyer_env.sim import quat_from_euler


def open_loop_bicopter(**sim_kwargs) -> np.ndarray:
    """4 worlds, ground contact + Crazyflie-fit ground effect, one on the launch platform."""
    rng = np.random.default_rng(123)
    p = BicopterParams.cw()
    sim = Simulator(p, 4, **{"ground_effect": True, **sim_kwargs})
    sim.reset(position=[(0, 0, 0.3), (0.2, 0, 0.05), (0, 0.1, 1.0), (0, 0, p.foot_depth)],
              velocity=rng.normal(0, 0.3, (4, 3)), quaternion=quat_from_euler(*rng.normal(0, 0.2, (3, 4))),
              body_rates=np.c_[rng.normal(0, 1, (4, 2)), rng.normal(30, 5, 4)], thrusts=rng.uniform(0, 0.2, (4, 2)))
    sim.reset([3], position=(0, 0, p.foot_depth), on_platform=True, platform_target=10.0)
    sim.wind[:] = rng.normal(0, 0.3, (4, 3))
    out = []
    for k in range(60):
        cmd = rng.uniform(0.05, 0.2, (4, 2))
        sim.step(cmd, 10)
        if k % 20 == 19:
            out.append(sim.state.copy())
    return np.concatenate(out)


def open_loop_quad(**sim_kwargs) -> np.ndarray:
    rng = np.random.default_rng(7)
    q = QuadParams()
    sim = Simulator(q, 2, **{"ground_effect": True, **sim_kwargs})
    sim.reset(position=[(0, 0, 0.2), (0, 0, 1.0)], body_rates=rng.normal(0, 1, (2, 3)),
              thrusts=[q.hover_thrust_per_motor] * 4)
    out = []
    for k in range(40):
        sim.step(q.hover_thrust_per_motor * rng.uniform(0.8, 1.2, (2, 4)), 10)
        if k % 20 == 19:
            out.append(sim.state.copy())
    return np.concatenate(out)


def closed_loop() -> dict[str, np.ndarray]:
    """Paper scenarios (sensors, on-board loop, launch-platform release), shortened."""
    b = bicopter_flight(seed=3, time_scale=0.12)
    q = quad_flight(seed=4, time_scale=0.12)
    idx = lambda n: np.linspace(0, n - 1, 6).astype(int)  # noqa: E731
    return {
        "bicopter_flight_position": b.position[idx(len(b.t)), 0],
        "bicopter_flight_xi": b.xi[idx(len(b.t)), 0],
        "bicopter_flight_yaw_rate": b.yaw_rate[idx(len(b.t)), 0],
        "quad_flight_position": q.position[idx(len(q.t)), 0],
        "quad_flight_xi": q.xi[idx(len(q.t)), 0],
    }


def compute() -> dict[str, np.ndarray]:
    return {"open_loop_bicopter": open_loop_bicopter(), "open_loop_quad": open_loop_quad(), **closed_loop()}


def to_json(data: dict[str, np.ndarray]) -> dict:
    return {k: {"shape": list(v.shape), "hex": [float(x).hex() for x in np.asarray(v, float).ravel()]} for k, v in data.items()}


def from_json(blob: dict) -> dict[str, np.ndarray]:
    return {k: np.array([float.fromhex(h) for h in v["hex"]]).reshape(v["shape"]) for k, v in blob.items()}


if __name__ == "__main__":
    path = pathlib.Path(__file__).with_name("paper_reference.json")
    path.write_text(json.dumps(to_json(compute()), indent=0) + "\n")
    print(f"wrote {path}")
