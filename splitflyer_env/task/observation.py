"""One module's observation: one layout, one compiled builder, for every env.

A module's observation (what its ground station and its own board know) starts with the
**module block**, the whole observation of ``SplitFlyer/Bicopter-v0`` and ``Quadcopter-v0``;
the multi-agent env appends its own entries after it (:data:`MULTIAGENT_EXTRAS`), so a policy
trained on ``Bicopter-v0`` reads the same entries, in the same order and units, on a split module
of ``splitflyer_v0``. With two look-ahead times and a 3-channel action (23 + 3 with a baseline):

=======================  ======  ==============================================================
slot                     width   entry
=======================  ======  ==============================================================
``position_error``       3       p_meas - p_ref(t), m (world frame)
``velocity_error``       3       v_meas - v_ref(t), m/s
``lookahead``            3 n_la  p_ref(t + la_j) - p_ref(t), m, one row per look-ahead time
``thrust_axis``          3       z_b in the world frame (mocap), -
``gyro``                 3       gyro body rates, rad/s (mean over the body's boards)
``yaw``                  2       sin psi, cos psi of the fused yaw estimate
``action``               A       the previous clipped action of the action type (A channels)
``baseline_command``     0 or B  residual action types: the baseline's command in thrust_torque
                                 action units, (u - offset) / scale
=======================  ======  ==============================================================

The table is :class:`ObsLayout`; :func:`module_obs` writes the module block of one row.
"""

from __future__ import annotations

import math

from .._jit import jit

_jit = jit()

# the multi-agent env's entries after the module block (name, width)
MULTIAGENT_EXTRAS = (("reference_acceleration", 3), ("reference_position", 3), ("x_axis", 3), ("mode", 1),
                     ("time_to_split", 1))
SPLIT_REQUEST_EXTRA = ("split_request", 1)  # split_on_request: the previous request channel


class ObsLayout:
    """Named slots of one module's observation (see the module docstring).

    ``layout["gyro"]`` is the slot's ``slice``; ``layout.size`` the observation size;
    ``layout.module_size`` the size of the module block (the ``Bicopter-v0`` observation);
    ``layout.names`` the slot names in order; ``layout.describe()`` one line per slot.
    """

    def __init__(self, n_lookahead: int, act_dim: int, n_base: int, extras=()):
        slots = [("position_error", 3), ("velocity_error", 3), ("lookahead", 3 * int(n_lookahead)),
                 ("thrust_axis", 3), ("gyro", 3), ("yaw", 2), ("action", int(act_dim)),
                 ("baseline_command", int(n_base))]
        self.module_size = sum(w for _, w in slots)
        slots += [(str(n), int(w)) for n, w in extras]
        self.widths = dict(slots)
        self.slices: dict[str, slice] = {}
        i = 0
        for name, w in slots:
            if name in self.slices:
                raise ValueError(f"duplicate observation slot {name!r}")
            self.slices[name] = slice(i, i + w)
            i += w
        self.size = i
        self.names = tuple(n for n, _ in slots)

    def __getitem__(self, name: str) -> slice:
        try:
            return self.slices[name]
        except KeyError:
            raise KeyError(f"no observation slot {name!r}; slots: {list(self.names)}") from None

    def start(self, name: str) -> int:
        return self[name].start

    def describe(self) -> str:
        return "\n".join(f"{s.start:3d}-{s.stop - 1:3d}  {n}" for n, s in self.slices.items() if s.stop > s.start)

    def __eq__(self, other) -> bool:
        return isinstance(other, ObsLayout) and self.slices == other.slices

    def __repr__(self) -> str:
        return f"ObsLayout({', '.join(f'{n}={self.widths[n]}' for n in self.names)})"


@_jit
def module_obs(o, pos, vel, rot, gyro, psi, ref, ref_la, a, n_act, base, base_offset, base_scale):
    """Write the module block of one observation row ``o`` (float32 or float64) and return the
    index after it.

    ``pos``, ``vel`` (3,) measured; ``rot`` (3, 3) measured body -> world rotation; ``gyro``
    (n_imu, 3) the boards' rates (their mean is observed); ``psi`` the fused yaw; ``ref`` (>= 6,)
    p_ref, v_ref; ``ref_la`` (n_la, 3) the look-ahead reference positions; ``a`` the previous
    clipped action (its first ``n_act`` entries); ``base`` (B,) the baseline command, observed as
    ``(base - base_offset) / base_scale`` (B = 0: none).
    """
    for i in range(3):
        o[i] = pos[i] - ref[i]
        o[3 + i] = vel[i] - ref[3 + i]
    k = 6
    for la in range(ref_la.shape[0]):
        for i in range(3):
            o[k + i] = ref_la[la, i] - ref[i]
        k += 3
    for i in range(3):
        o[k + i] = rot[i, 2]
    k += 3
    n_imu = gyro.shape[0]
    for i in range(3):
        s = 0.0
        for b in range(n_imu):
            s += gyro[b, i]
        o[k + i] = s / n_imu
    k += 3
    o[k] = math.sin(psi)
    o[k + 1] = math.cos(psi)
    k += 2
    for i in range(n_act):
        o[k + i] = a[i]
    k += n_act
    for i in range(base.shape[0]):
        o[k + i] = (base[i] - base_offset[i]) / base_scale[i]
    return k + base.shape[0]
