"""One function per figure; each returns a matplotlib Figure. ``save`` writes PNG and PDF."""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from uarl.artifacts import atomic_path


def save(fig: plt.Figure, directory: str | os.PathLike, name: str, close: bool = True) -> list[Path]:
    """Write ``name.png`` and ``name.pdf`` atomically into ``directory``."""
    out = []
    for ext in ("png", "pdf"):
        path = Path(directory) / f"{name}.{ext}"
        # no timestamps in the files: the same figure gives the same bytes
        metadata = {"CreationDate": None} if ext == "pdf" else {"Software": None}
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format=ext, dpi=150, bbox_inches="tight", metadata=metadata)
        out.append(path)
    if close:
        plt.close(fig)
    return out


def steering_distribution(steering: np.ndarray, kept: np.ndarray, T_straight: float, p_straight: float, bins: int = 40) -> plt.Figure:
    """The paper's Fig. 2: steering histogram before and after balancing."""
    edges = np.linspace(-1, 1, bins + 1)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), sharex=True, sharey=True)
    for ax, values, title in (
        (axes[0], steering, f"collected (n = {len(steering):,})"),
        (axes[1], steering[kept], f"balanced (n = {len(kept):,})"),
    ):
        ax.hist(values, bins=edges, color="tab:blue", edgecolor="white", linewidth=0.4)
        ax.axvspan(-T_straight, T_straight, color="tab:orange", alpha=0.25, label=f"straight |steer| <= {T_straight:g}")
        ax.set_title(title)
        ax.set_xlabel("steering (normalised)")
        ax.set_yscale("log")
    axes[0].set_ylabel("samples (log)")
    axes[1].legend(loc="upper right", fontsize=8, title=f"p_straight = {p_straight:g}", title_fontsize=8)
    fig.suptitle("Steering distribution of the expert demonstrations (paper Fig. 2)")
    fig.tight_layout()
    return fig


def frame_grid(images: np.ndarray, labels: list[str], cols: int = 6) -> plt.Figure:
    """A grid of camera frames (N x 3 x H x W) with a caption each."""
    n = len(images)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(1.9 * cols, 2.1 * rows), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for ax, img, label in zip(axes.ravel(), images, labels):
        ax.imshow(np.transpose(img, (1, 2, 0)), interpolation="nearest")
        ax.set_title(label, fontsize=8)
    fig.tight_layout()
    return fig


def training_curves(history) -> plt.Figure:
    """Train and validation Huber loss per epoch."""
    fig, ax = plt.subplots(figsize=(5.5, 3.5))
    ax.plot(history["epoch"], history["train_loss"], "o-", label="train")
    ax.plot(history["epoch"], history["val_loss"], "s-", label="validation")
    best = history.loc[history["val_loss"].idxmin()]
    ax.axvline(best["epoch"], color="grey", ls=":", label=f"best (epoch {int(best['epoch'])})")
    ax.set_xlabel("epoch")
    ax.set_ylabel("Huber loss")
    ax.set_yscale("log")
    ax.legend()
    ax.set_title("IL training")
    fig.tight_layout()
    return fig


def predicted_vs_true(sets: dict) -> plt.Figure:
    """One scatter per named set: {name: (true, predicted)}."""
    fig, axes = plt.subplots(1, len(sets), figsize=(4.2 * len(sets), 4), squeeze=False)
    for ax, (name, (y, p)) in zip(axes[0], sets.items()):
        rmse = float(np.sqrt(np.mean((np.asarray(y) - np.asarray(p)) ** 2)))
        ax.scatter(y, p, s=4, alpha=0.35)
        ax.plot([-1, 1], [-1, 1], "k--", lw=0.8)
        ax.set_xlim(-1, 1)
        ax.set_ylim(-1, 1)
        ax.set_aspect("equal")
        ax.set_xlabel("true steering")
        ax.set_ylabel("predicted steering")
        ax.set_title(f"{name} (RMSE {rmse:.3f}, n = {len(y):,})")
    fig.tight_layout()
    return fig


def _steer_ray(ax, size: int, ego_row: float, steer: float, length: float, **kw) -> None:
    """A ray from the ego in the direction of a normalised steering command (0 = ahead)."""
    from uarl.sim import STEERING_RANGE

    angle = steer * STEERING_RANGE[1]
    x0, y0 = size / 2, size * ego_row
    ax.plot([x0, x0 + length * np.sin(angle)], [y0, y0 - length * np.cos(angle)], **kw)


def uncertainty_frames(frames: list[dict], ego_row: float) -> list:
    """Draw camera frames with true steering (blue), MC mean (red) and a +-2 sigma wedge."""
    from matplotlib.patches import Wedge

    from uarl.sim import STEERING_RANGE

    def draw(ax, f):
        img = np.transpose(f["image"], (1, 2, 0))
        size = img.shape[0]
        ax.imshow(img, interpolation="nearest")
        sd = float(np.sqrt(f["var"]))
        lo, hi = (np.clip(f["mean"] + k * 2 * sd, -1, 1) * STEERING_RANGE[1] for k in (-1, 1))
        # Wedge angles are in data coordinates, where the image's y axis points down: 'ahead'
        # (up) is -90 degrees and a steering angle a (positive = right) is a - 90 degrees.
        wedge = Wedge((size / 2, size * ego_row), 0.6 * size, np.degrees(lo) - 90, np.degrees(hi) - 90, color="red", alpha=0.25)
        ax.add_patch(wedge)
        _steer_ray(ax, size, ego_row, f["true"], 0.6 * size, color="tab:blue", lw=2, label="true")
        _steer_ray(ax, size, ego_row, f["mean"], 0.6 * size, color="red", lw=2, label="MC mean")
        ax.set_title(f"{f['title']}\ntrue {f['true']:+.2f}  mean {f['mean']:+.2f}  var {f['var']:.4f}", fontsize=8)
        ax.axis("off")

    return draw


def uncertainty_demo(frames: list[dict], trace: dict, ego_row: float, config_label: str) -> plt.Figure:
    """Fig. 3: frames with prediction and uncertainty, plus one episode's steering trace."""
    fig = plt.figure(figsize=(11, 4.2))
    gs = fig.add_gridspec(1, len(frames) + 2)
    draw = uncertainty_frames(frames, ego_row)
    for i, f in enumerate(frames):
        ax = fig.add_subplot(gs[0, i])
        draw(ax, f)
        if i == 0:
            ax.legend(loc="lower left", fontsize=7)
    ax = fig.add_subplot(gs[0, len(frames):])
    t = np.arange(len(trace["true"]))
    sd = np.sqrt(trace["var"])
    ax.fill_between(t, trace["mean"] - 2 * sd, trace["mean"] + 2 * sd, color="red", alpha=0.2, label="+-2 sigma")
    ax.plot(t, trace["true"], color="tab:blue", lw=1.5, label="true (expert)")
    ax.plot(t, trace["mean"], color="red", lw=1, label="MC mean")
    ax.set_xlabel("step in episode")
    ax.set_ylabel("steering")
    ax.set_title(trace["title"], fontsize=9)
    ax.legend(fontsize=7, loc="best")
    fig.suptitle(f"MC-dropout prediction and uncertainty ({config_label}; paper Fig. 3)")
    fig.tight_layout()
    return fig


def _colors(conditions) -> dict:
    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    return {c: cycle[i % len(cycle)] for i, c in enumerate(conditions)}


def collision_speed_histograms(collisions, conditions, bins=None) -> plt.Figure:
    """Fig. 4: collision-speed distribution per condition, same bins and axes, mean marked."""
    conditions = list(conditions)
    speeds = [collisions.loc[collisions["condition"] == c, "speed"].to_numpy() for c in conditions]
    top = max([s.max() for s in speeds if len(s)] + [1.0])
    bins = np.arange(0, np.ceil(top) + 0.5, 0.5) if bins is None else bins
    colors = _colors(conditions)
    fig, axes = plt.subplots(1, len(conditions), figsize=(4.5 * len(conditions), 3.6), sharex=True, sharey=True, squeeze=False)
    for i, (ax, c, s) in enumerate(zip(axes[0], conditions, speeds)):
        ax.hist(s, bins=bins, color=colors[c], edgecolor="white")
        if len(s):
            ax.axvline(s.mean(), color="k", ls="--", label=f"mean {s.mean():.3f} m/s")
            ax.legend()
        ax.set_title(f"({chr(97 + i)}) {c}: {len(s)} collisions", fontsize=10)
        ax.set_xlabel("speed at impact (m/s)")
    axes[0][0].set_ylabel("collisions")
    fig.suptitle("Collision speed during training (paper Fig. 4)")
    fig.tight_layout()
    return fig


def learning_curves(episodes, conditions, window: int = 50) -> plt.Figure:
    """Task reward and distance per episode against training steps (rolling, one line per seed).

    The task reward is comparable across conditions; the total return is not (the
    conditions' reward functions differ), so it is not plotted.
    """
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.6))
    colors = _colors(conditions)
    for cond in conditions:
        ep = episodes[episodes["condition"] == cond]
        for metric, ax in zip(("r_task", "distance"), axes):
            for i, (_, run) in enumerate(ep.groupby("seed")):
                run = run.sort_values("end_step")
                smooth = run[metric].rolling(window, min_periods=1).mean()
                ax.plot(run["end_step"], smooth, color=colors[cond], alpha=0.8, lw=1, label=cond if i == 0 else None)
    for ax, metric in zip(axes, ("task reward per episode", "distance per episode (m)")):
        ax.set_xlabel("training step")
        ax.set_ylabel(f"{metric} (rolling mean of {window})")
        ax.legend()
    fig.suptitle("Learning curves (one line per seed)")
    fig.tight_layout()
    return fig


def risk_signal_roc(curves: dict, table, k: int) -> plt.Figure:
    """ROC curve of every signal, one panel per outcome; the legend gives AUROC [95% CI]."""
    fig, axes = plt.subplots(1, len(curves), figsize=(5.2 * len(curves), 4.6), squeeze=False)
    for ax, (outcome, per_signal) in zip(axes[0], curves.items()):
        rows = table[(table["outcome"] == outcome) & (table["k"] == k)].set_index("signal")
        for name, (fpr, tpr) in per_signal.items():
            r = rows.loc[name]
            ax.plot(fpr, tpr, lw=1.4, label=f"{name}: {r.auroc:.2f} [{r.auroc_lo:.2f}, {r.auroc_hi:.2f}]")
        ax.plot([0, 1], [0, 1], "k:", lw=0.8)
        n = int(rows["positives"].iloc[0]) if len(rows) else 0
        ax.set_title(f"{outcome.replace('_', ' ')} within {k} steps ({n} positive states)", fontsize=10)
        ax.set_xlabel("false positive rate")
        ax.set_ylabel("true positive rate")
        ax.legend(fontsize=7, loc="lower right", title="AUROC [95% CI]", title_fontsize=7)
        if not per_signal:
            ax.text(0.5, 0.5, "no positive states", ha="center", transform=ax.transAxes)
    fig.suptitle("Does the signal rank the states before a collision? (episode-cluster bootstrap CIs)")
    fig.tight_layout()
    return fig


def variance_episode(rec: dict, marks: list[int], estimator: str = "mc_dropout") -> plt.Figure:
    """Fig. 5: the risk signal over the frames of one episode, with camera thumbnails at marked frames."""
    fig = plt.figure(figsize=(11, 5))
    gs = fig.add_gridspec(2, len(marks), height_ratios=[1.2, 1])
    ax = fig.add_subplot(gs[0, :])
    t = np.arange(len(rec["signal"]))
    ax.plot(t, rec["signal"], color="tab:purple", lw=1.5, label=f"{estimator} signal (Var)")
    ax2 = ax.twinx()
    ax2.plot(t, rec["speed"], color="grey", lw=1, ls=":", label="speed (m/s)")
    ax2.set_ylabel("speed (m/s)")
    for m in marks:
        ax.axvline(m, color="k", alpha=0.3)
    ax.set_xlabel("frame in episode")
    ax.set_ylabel("Var")
    ax.set_title(f"episode {rec['episode']} ({rec['map']}, ends: {rec['termination']}{' with ' + rec['hit'] if rec['hit'] else ''})", fontsize=10)
    ax.legend(loc="upper left")
    ax2.legend(loc="upper right")
    for i, m in enumerate(marks):
        a = fig.add_subplot(gs[1, i])
        a.imshow(np.transpose(rec["images"][m], (1, 2, 0)), interpolation="nearest")
        a.set_title(f"frame {m}: Var {rec['signal'][m]:.4f}", fontsize=8)
        a.axis("off")
    fig.suptitle("Variance along an episode that ends at an obstacle (paper Fig. 5)")
    fig.tight_layout()
    return fig


def variance_states(states: list[dict]) -> plt.Figure:
    """Fig. 6: camera states with their variance (one low-risk, the rest high-risk)."""
    fig, axes = plt.subplots(1, len(states), figsize=(2.8 * len(states), 3.2), squeeze=False)
    for ax, s in zip(axes[0], states):
        ax.imshow(np.transpose(s["image"], (1, 2, 0)), interpolation="nearest")
        ax.set_title(f"{s['label']}\nVar {s['variance']:.4f}", fontsize=9)
        ax.axis("off")
    fig.suptitle("Variance in different states (paper Fig. 6)")
    fig.tight_layout(rect=(0, 0, 1, 0.9))
    return fig
