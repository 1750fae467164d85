"""Frames of KambaraEnv: top view and depth profile (truth vs estimate with a 2-sigma
ellipse), attitude and thrusts. Matplotlib draws into an off-screen canvas, so
``rgb_array`` works without a display; ``human`` shows the same figure in a window when
the backend can."""

from __future__ import annotations

import math

import numpy as np

from estimators.angles import wrap_angle
from kambara_env.vehicle.dynamics import PHI, PSI, THETA, X, Y, Z

_HISTORY = 2000


def ellipse_points(cov: np.ndarray, n_sigma: float = 2.0, n: int = 48) -> np.ndarray:
    """(n, 2) points of the n-sigma ellipse of a 2x2 covariance, centred at 0."""
    vals, vecs = np.linalg.eigh(0.5 * (cov + cov.T))
    radii = n_sigma * np.sqrt(np.maximum(vals, 0.0))
    t = np.linspace(0.0, 2.0 * math.pi, n)
    circle = np.stack([np.cos(t), np.sin(t)], axis=1)
    return (circle * radii) @ vecs.T


class Renderer:
    """Keeps the trails of one env and draws them; one figure per env, reused."""

    def __init__(self, env, width_px: int = 640, height_px: int = 400):
        import matplotlib

        if env.render_mode == "rgb_array":
            matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        self.env = env
        self.plt = plt
        dpi = 80
        self.fig = plt.figure(figsize=(width_px / dpi, height_px / dpi), dpi=dpi)
        if env.render_mode == "rgb_array":
            FigureCanvasAgg(self.fig)
        grid = self.fig.add_gridspec(2, 3, width_ratios=[1.4, 1.4, 1.0])
        self.ax_top = self.fig.add_subplot(grid[:, 0])
        self.ax_depth = self.fig.add_subplot(grid[0, 1])
        self.ax_att = self.fig.add_subplot(grid[1, 1])
        self.ax_thr = self.fig.add_subplot(grid[:, 2])
        self.reset()

    def reset(self) -> None:
        self.t, self.truth, self.est = [], [], []

    def record(self) -> None:
        """Append the env's current truth and estimate to the trails (every step)."""
        env = self.env
        self.t.append(env.t)
        self.truth.append(env.state.copy())
        self.est.append(env.estimator.x.copy())
        if len(self.t) > _HISTORY:
            del self.t[0], self.truth[0], self.est[0]

    def draw(self, human: bool = False):
        if not self.t or self.t[-1] != self.env.t:
            self.record()
        env = self.env
        truth, est = np.array(self.truth), np.array(self.est)
        ref = env.task.reference()
        cov = env.estimator.P[np.ix_([X, Y], [X, Y])]

        ax = self.ax_top
        ax.cla()
        ax.plot(truth[:, Y], truth[:, X], "b-", lw=1, label="truth")
        ax.plot(est[:, Y], est[:, X], "r--", lw=1, label="estimate")
        ring = ellipse_points(cov) + est[-1, [X, Y]]
        ax.plot(ring[:, 1], ring[:, 0], "r:", lw=1, label="2 sigma")
        ax.plot(ref.position[1], ref.position[0], "g*", ms=10, label="target")
        heading = truth[-1, PSI]
        ax.arrow(truth[-1, Y], truth[-1, X], 0.3 * math.sin(heading), 0.3 * math.cos(heading),
                 head_width=0.08, color="b")
        ax.set_xlabel("y east [m]")
        ax.set_ylabel("x north [m]")
        ax.set_title(f"top view  t = {env.t:.1f} s", fontsize=9)
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(fontsize=6, loc="upper right")

        ax = self.ax_depth
        ax.cla()
        ax.plot(self.t, truth[:, Z], "b-", lw=1)
        ax.plot(self.t, est[:, Z], "r--", lw=1)
        sd = env.estimator.std[Z]
        ax.fill_between([self.t[-1]], est[-1, Z] - 2 * sd, est[-1, Z] + 2 * sd, color="r",
                        alpha=0.3)
        ax.axhline(ref.position[2], color="g", lw=0.8)
        ax.axhline(env.max_depth, color="k", lw=0.8, ls=":")
        ax.invert_yaxis()
        ax.set_ylabel("depth [m]", fontsize=8)
        ax.tick_params(labelsize=7)

        ax = self.ax_att
        ax.cla()
        labels = ["roll", "pitch", "yaw err"]
        true_deg = np.degrees([truth[-1, PHI], truth[-1, THETA],
                               wrap_angle(ref.heading - truth[-1, PSI])])
        est_deg = np.degrees([est[-1, PHI], est[-1, THETA], wrap_angle(ref.heading - est[-1, PSI])])
        pos = np.arange(3)
        ax.bar(pos - 0.2, true_deg, 0.4, color="b", label="truth")
        ax.bar(pos + 0.2, est_deg, 0.4, color="r", label="estimate")
        ax.set_xticks(pos, labels, fontsize=7)
        ax.set_ylabel("[deg]", fontsize=8)
        ax.tick_params(labelsize=7)

        ax = self.ax_thr
        ax.cla()
        thrust = env.plant_thrusters.thrust
        ax.barh(np.arange(5), thrust, color=["c", "c", "m", "m", "m"])
        ax.set_yticks(np.arange(5), ["T1", "T2", "T3", "T4", "T5"], fontsize=7)
        limit = float(np.max(env.plant_thrusters.forward_max))
        ax.set_xlim(-limit, limit)
        ax.set_xlabel("thrust [N]", fontsize=8)
        ax.tick_params(labelsize=7)

        self.fig.tight_layout()
        self.fig.canvas.draw()
        if human:
            self.plt.pause(1.0 / env.metadata["render_fps"])
            return None
        frame = np.asarray(self.fig.canvas.buffer_rgba())[..., :3]
        return frame.copy()

    def close(self) -> None:
        self.plt.close(self.fig)
