"""PNG figures like the paper's Fig. 2 (FL+UDE) and Fig. 3 (three designs)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from plant_emulator.bench.reference import Trace  # noqa: E402

AXES = ("phi (roll)", "psi (yaw)", "theta (pitch)")


def figure2(trace: Trace, path: Path) -> Path:
    """Angles, true vs estimated lumped uncertainty, torques of one (UDE) run."""
    fig, grid = plt.subplots(3, 3, figsize=(13, 9), sharex=True)
    for i in range(3):
        grid[0, i].plot(trace.t_s, np.degrees(trace.angle_rad[:, i]))
        grid[0, i].set_title(f"{AXES[i]} angle")
        grid[0, i].set_ylabel("deg")
        grid[1, i].plot(trace.t_s, trace.d_true_rad_s2[:, i], label="d (true)")
        grid[1, i].plot(trace.t_s, trace.d_hat_rad_s2[:, i], "--", label="d_hat (UDE)")
        grid[1, i].set_ylabel("rad/s^2")
        grid[1, i].set_title(f"{AXES[i]} lumped uncertainty")
        grid[1, i].legend(loc="upper right", fontsize=8)
        grid[2, i].plot(trace.t_s, trace.torque_nm[:, i] / 1e3)
        grid[2, i].set_ylabel("kN m")
        grid[2, i].set_xlabel("t (s)")
        grid[2, i].set_title(f"{AXES[i]} torque")
    fig.suptitle(f"Design {trace.design.name}: regulation, estimation, torque")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def figure3(traces: list[Trace], path: Path) -> Path:
    """Angles and torques of the three designs side by side."""
    fig, grid = plt.subplots(2, 3, figsize=(13, 7), sharex=True)
    for tr in traces:
        for i in range(3):
            grid[0, i].plot(
                tr.t_s, np.degrees(np.clip(tr.angle_rad[:, i], -1.0, 1.0)), label=tr.design.name
            )
            grid[1, i].plot(tr.t_s, tr.torque_nm[:, i] / 1e3, label=tr.design.name)
    for i in range(3):
        grid[0, i].set_title(f"{AXES[i]} angle")
        grid[0, i].set_ylabel("deg")
        grid[0, i].legend(fontsize=8)
        grid[1, i].set_title(f"{AXES[i]} torque")
        grid[1, i].set_ylabel("kN m")
        grid[1, i].set_xlabel("t (s)")
    fig.suptitle("Comparison of the designs (paper Fig. 3)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
