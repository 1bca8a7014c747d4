"""Figures of chapter 2: analogues of thesis figures 2.5 and 2.6."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from bilateral.experiments import ch2
from bilateral.experiments.result import ExperimentResult
from bilateral.plotting.registry import figures_for
from bilateral.sim.simulator import Trajectory

LEADER = "tab:blue"
FOLLOWER = "tab:red"


def _scored(traj: Trajectory) -> tuple[Trajectory, np.ndarray]:
    scored = traj.window(int(traj.meta.get("n_transient", 0)))
    t = scored["t"] - scored["t"][0]
    return scored, t


def _positions_forces(ax_pos, ax_f, traj: Trajectory, title: str) -> None:
    s, t = _scored(traj)
    ax_pos.plot(t, s["obs"][:, 0], color=LEADER, label="$x_l$")
    ax_pos.plot(t, s["obs"][:, 2], color=FOLLOWER, ls="--", label="$x_f$")
    ax_pos.set_ylabel("position [rad]")
    ax_pos.set_title(title)
    ax_pos.legend(loc="upper right", fontsize=8)
    ax_f.plot(t, -s["u"][:, 0], color=LEADER, label="$-f_l$")
    ax_f.plot(t, -s["f_e_meas"], color=FOLLOWER, ls="--", label="$-f_e$")
    ax_f.set_ylabel("torque [Nm]")
    ax_f.set_xlabel("time in trial [s]")
    ax_f.legend(loc="upper right", fontsize=8)


@figures_for(ch2.AUTOTUNE)
def plot_autotune(result: ExperimentResult, out_dir: Path) -> list[Path]:
    """Figure 2.5 (metric per trial; worst and best trials) and figure 2.6 (validation run)."""
    s = result.summary
    trials = s["trials"]
    paths = []

    fig = plt.figure(figsize=(11, 7), constrained_layout=True)
    gs = fig.add_gridspec(3, 2, height_ratios=[1.1, 1, 1])
    ax = fig.add_subplot(gs[0, :])
    wall = [t["wall_time_s"] for t in trials]
    metric = [t["metric"] for t in trials]
    init = [t["initial"] for t in trials]
    ax.plot(wall, metric, "-", color="0.6")
    ax.plot(
        [w for w, i in zip(wall, init) if i],
        [m for m, i in zip(metric, init) if i],
        "s",
        color="tab:orange",
        label="initial points",
    )
    ax.plot(
        [w for w, i in zip(wall, init) if not i],
        [m for m, i in zip(metric, init) if not i],
        "o",
        color="tab:green",
        label="BO proposals",
    )
    ax.set_yscale("log")
    ax.set_xlabel("wall time [s]")
    ax.set_ylabel("metric (2.27)")
    ax.set_title("(a) performance metric per trial")
    ax.legend(fontsize=8)
    worst, best = s["worst_observed"]["index"], s["best_observed"]["index"]
    _positions_forces(
        fig.add_subplot(gs[1, 0]),
        fig.add_subplot(gs[2, 0]),
        result.trajectories[f"trial_{worst:02d}"],
        f"(b) worst trial #{worst}, metric {metric[worst]:.3g}",
    )
    _positions_forces(
        fig.add_subplot(gs[1, 1]),
        fig.add_subplot(gs[2, 1]),
        result.trajectories[f"trial_{best:02d}"],
        f"(c) best trial #{best}, metric {metric[best]:.3g}",
    )
    p = out_dir / "fig2_5_autotune.png"
    fig.savefig(p, dpi=120)
    plt.close(fig)
    paths.append(p)

    paths.append(
        _plot_closed_loop(
            result.trajectories["validation"],
            result.extras["moving_window_metric"],
            out_dir / "fig2_6_validation.png",
            f"validation of the GP minimiser, metric {s['validation']['metric']:.3g}",
        )
    )
    return paths


def _plot_closed_loop(traj: Trajectory, mw: np.ndarray, path: Path, title: str) -> Path:
    sc, t = _scored(traj)
    fig, axes = plt.subplots(4, 1, figsize=(8, 9), sharex=True, constrained_layout=True)
    axes[0].plot(t, sc["obs"][:, 0], color=LEADER, label="$x_l$")
    axes[0].plot(t, sc["obs"][:, 2], color=FOLLOWER, ls="--", label="$x_f$")
    axes[0].set_ylabel("position [rad]")
    axes[0].set_title(f"(a) positions - {title}")
    axes[1].plot(t, sc["obs"][:, 1], color=LEADER, label="$\\dot x_l$")
    axes[1].plot(t, sc["obs"][:, 3], color=FOLLOWER, ls="--", label="$\\dot x_f$")
    axes[1].set_ylabel("velocity [rad/s]")
    axes[1].set_title("(b) velocities")
    axes[2].plot(t, -sc["u"][:, 0], color=LEADER, label="$-f_l$")
    axes[2].plot(t, -sc["f_e_meas"], color=FOLLOWER, ls="--", label="$-f_e$")
    axes[2].set_ylabel("torque [Nm]")
    axes[2].set_title("(c) leader and environment torques")
    axes[3].plot(t, mw, color="k")
    axes[3].set_ylabel("moving metric")
    axes[3].set_xlabel("time [s]")
    axes[3].set_title("(d) moving-window metric")
    for a in axes[:3]:
        a.legend(loc="upper right", fontsize=8)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


@figures_for(ch2.MPC)
def plot_run(result: ExperimentResult, out_dir: Path) -> list[Path]:
    """One closed-loop run, laid out like figure 2.6."""
    return [
        _plot_closed_loop(
            result.trajectories["run"],
            result.extras["moving_window_metric"],
            out_dir / "closed_loop.png",
            f"metric {result.summary['metric']:.3g}",
        )
    ]


@figures_for(ch2.ONLINE)
def plot_online(result: ExperimentResult, out_dir: Path) -> list[Path]:
    """The online stage (5.2.1): the true ``k_e`` against the estimate and the prediction model's
    ``k_e`` of the adaptive run, and the metric (2.27) of each segment for the three runs."""
    trajs, s = result.trajectories, result.summary
    t = trajs["adaptive"]
    fig, (ax_k, ax_m) = plt.subplots(2, 1, figsize=(8, 6), constrained_layout=True)
    ax_k.plot(t["t"], t["k_e_true"], color="black", label="true $k_e$")
    ax_k.plot(t["t"], t["k_hat"], color=FOLLOWER, lw=0.8, label=r"estimate $\hat k_e$")
    ax_k.plot(t["t"], t["k_model"], color=LEADER, ls="--", label="prediction model's $k_e$")
    ax_k.set_xlabel("time [s]")
    ax_k.set_ylabel("$k_e$ [Nm/rad]")
    ax_k.set_title("online estimate of the environment and the model that follows it")
    ax_k.legend(loc="lower right", fontsize=8)
    kinds = [k for k in ("fixed", "adaptive", "oracle") if k in s["arms"]]
    n = len(s["segments"])
    width = 0.8 / len(kinds)
    for j, kind in enumerate(kinds):
        metrics = [seg["metric"] for seg in s["arms"][kind]]
        ax_m.bar(np.arange(n) + (j - (len(kinds) - 1) / 2) * width, metrics, width, label=kind)
    ax_m.set_xticks(np.arange(n), [f"$k_e$ = {seg['k_e']:g}" for seg in s["segments"]])
    ax_m.set_ylabel("metric (2.27)")
    ax_m.set_yscale("log")
    ax_m.set_title("each segment, scored after its first adapt.score_after seconds")
    ax_m.legend(fontsize=8)
    path = out_dir / "online_contextual.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return [path]
