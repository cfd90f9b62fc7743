"""Offscreen 3D view of one arena of the multi-agent env: every body (docked quadcopter or the two
modules), each module's propellers coloured by its spin direction, references and the falling
attachment, in axes fixed for the episode (:meth:`ArenaRenderer.view_box`: a video does not jump).
Headless (matplotlib Agg on a private Figure); ``human`` reuses the single-agent renderer's window
code."""

from __future__ import annotations

import math

import numpy as np

from ..envs.render import WorldRenderer
from ..world import N_MODULES

_COLORS = ("tab:red", "tab:blue")  # Bicopter-CW, Bicopter-CCW


class ArenaRenderer(WorldRenderer):
    """Renders arena ``arena`` of a :class:`~splitflyer_env.multiagent.core.MultiAgentTaskCore`."""

    def __init__(self, core, arena: int, size: tuple[int, int], fps: float):
        super().__init__(core, arena, size, fps)

    def _build(self) -> None:
        ax = self.ax
        ax.set_proj_type("persp")
        ax.set_box_aspect((1, 1, 0.8))
        ax.view_init(elev=20, azim=-70)
        core = self.core
        n = core.K * N_MODULES
        self.arms = [ax.plot([], [], [], color="k", lw=2.0)[0] for _ in range(n)]
        self.discs = [[ax.plot([], [], [], color=_COLORS[i % 2], lw=1.2)[0] for _ in range(2)] for i in range(n)]
        self.refs = [ax.plot([], [], [], "o", color=_COLORS[i % 2], ms=4, alpha=0.6)[0] for i in range(n)]
        (self.attach,) = ax.plot([], [], [], "s", color="0.3", ms=3)
        self.text = ax.text2D(0.02, 0.96, "", transform=ax.transAxes, fontsize=8, family="monospace")
        lo, hi = self.view_box()
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_zlim(lo[2], hi[2])
        self._built = True

    VIEW_MARGIN = 0.5  # m around the arena's reference points: the bodies' excursions stay in view

    def view_box(self) -> tuple[np.ndarray, np.ndarray]:
        """The fixed view of this arena (a video does not jump): a cube around every hover point and
        module point of its robots and their paths' reach (``core.reference_box``), ``VIEW_MARGIN`` more on each side, from the floor up, inside the
        arena's bounds."""
        core = self.core
        lo, hi = core.reference_box(core.robots_of([self.world]))
        lo, hi = lo - self.VIEW_MARGIN, hi + self.VIEW_MARGIN
        half = 0.5 * float(np.max(hi[:2] - lo[:2]))
        mid = 0.5 * (lo + hi)
        ax_, ay_, az_ = core.cfg.arena
        x0, x1 = max(mid[0] - half, -ax_), min(mid[0] + half, ax_)
        y0, y1 = max(mid[1] - half, -ay_), min(mid[1] + half, ay_)
        top = min(max(1.5, hi[2]), az_)
        return np.array([x0, y0, 0.0]), np.array([x1, y1, top])

    def render(self) -> np.ndarray:
        if not self._built:
            self._build()
        core = self.core
        wl = core.world
        robots = core.robots_of([self.world])
        Rm = wl.rotations()
        x = wl.body_state()
        circle = np.linspace(0.0, 2 * math.pi, 21)
        disc = np.stack([np.cos(circle), np.sin(circle), np.zeros_like(circle)], 1) * core.params.cw.prop_radius
        arm = core.params.cw.arm_length
        for j, r in enumerate(robots):
            for k in range(N_MODULES):
                i = j * N_MODULES + k
                R = Rm[r, k]
                c = (wl.quad.sim.position[r] + wl.quad.sim.rotation[r] @ wl.module_pos[k]) if wl.docked[r] else x[r, k, 0:3]
                alive = wl.docked[r] or wl.module_alive[r, k]
                ends = [c + R @ np.array([0.0, s * arm, 0.0]) for s in (1.0, -1.0)]
                if not alive:
                    ends = [c, c]
                self.arms[i].set_data_3d([ends[0][0], ends[1][0]], [ends[0][1], ends[1][1]], [ends[0][2], ends[1][2]])
                for s, e in enumerate(ends):
                    d = e + disc @ R.T
                    self.discs[i][s].set_data_3d(d[:, 0], d[:, 1], d[:, 2])
                ref = core.ref[r, k, 0:3]
                self.refs[i].set_data_3d([ref[0]], [ref[1]], [ref[2]])
        att = wl.attachment_position[robots][~wl.docked[robots]]
        self.attach.set_data_3d(att[:, 0], att[:, 1], att[:, 2])
        r0 = robots[0]
        mode = "docked" if wl.docked[r0] else "split"
        self.text.set_text(f"t={core.time[r0]:5.2f}s  {mode}  wz={x[r0, 0, 12]:+5.1f}/{x[r0, 1, 12]:+5.1f} rad/s")
        self.canvas.draw()
        return np.ascontiguousarray(np.asarray(self.canvas.buffer_rgba())[..., :3])


__all__ = ["ArenaRenderer"]
