"""One function per figure; each returns a matplotlib Figure. ``save`` writes PNG and PDF."""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from uarl.artifacts import write_figure


def save(fig: plt.Figure, directory: str | os.PathLike, name: str, close: bool = True) -> list[Path]:
    """Write ``name.png`` and ``name.pdf`` atomically into ``directory`` (``uarl.artifacts.write_figure``: no stamps in
    the files, so the same figure gives the same bytes)."""
    out = [write_figure(fig, Path(directory) / f"{name}.{ext}", dpi=150, tight=False, close=False, stamp_free=True)
           for ext in ("png", "pdf")]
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
    from uarl.scenario.sim import STEERING_RANGE

    angle = steer * STEERING_RANGE[1]
    x0, y0 = size / 2, size * ego_row
    ax.plot([x0, x0 + length * np.sin(angle)], [y0, y0 - length * np.cos(angle)], **kw)


def uncertainty_frames(frames: list[dict], ego_row: float) -> list:
    """Draw camera frames with true steering (blue), MC mean (red) and a +-2 sigma wedge."""
    from matplotlib.patches import Wedge

    from uarl.scenario.sim import STEERING_RANGE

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


def collision_speed_histograms(collisions, conditions, bins=None, cols: int = 4) -> plt.Figure:
    """Fig. 4: collision-speed distribution per condition (all seeds pooled), same bins and axes, mean marked."""
    conditions = list(conditions)
    speeds = [collisions.loc[collisions["condition"] == c, "speed"].to_numpy() for c in conditions]
    top = max([s.max() for s in speeds if len(s)] + [1.0])
    bins = np.arange(0, np.ceil(top) + 0.5, 0.5) if bins is None else bins
    colors = _colors(conditions)
    cols = min(cols, len(conditions))
    rows = int(np.ceil(len(conditions) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.2 * rows), sharex=True, sharey=True, squeeze=False)
    for i, ax in enumerate(axes.flat):
        if i >= len(conditions):
            ax.axis("off")
            continue
        c, s = conditions[i], speeds[i]
        ax.hist(s, bins=bins, color=colors[c], edgecolor="white")
        if len(s):
            ax.axvline(s.mean(), color="k", ls="--", label=f"mean {s.mean():.2f} m/s")
            ax.legend(fontsize=8)
        ax.set_title(f"({chr(97 + i)}) {c}: {len(s)} collisions", fontsize=9)
        if i // cols == rows - 1:
            ax.set_xlabel("speed at impact (m/s)")
    for r in range(rows):
        axes[r][0].set_ylabel("collisions")
    fig.suptitle("Collision speed during training, every seed pooled (paper Fig. 4)")
    fig.tight_layout()
    return fig


def _binned_mean(ep, metric: str, edges: np.ndarray) -> np.ndarray:
    """Per seed: mean of ``metric`` over the episodes ending in each step bin (rows: seeds)."""
    out = []
    for _, run in ep.groupby("seed"):
        idx = np.digitize(run["end_step"].to_numpy(), edges[1:-1])
        v = run[metric].to_numpy(float)
        out.append([v[idx == b].mean() if (idx == b).any() else np.nan for b in range(len(edges) - 1)])
    return np.array(out)


def learning_curves(episodes, conditions, total_steps: int | None = None, n_bins: int = 20) -> plt.Figure:
    """Task reward and distance per episode against training steps: mean over seeds per step bin,
    with the band of the seeds' standard error.

    The task reward is comparable across conditions; the total return is not (the
    conditions' reward functions differ), so it is not plotted.
    """
    total = total_steps or int(episodes["end_step"].max())
    edges = np.linspace(0, total, n_bins + 1)
    mid = (edges[:-1] + edges[1:]) / 2
    fig, axes = plt.subplots(1, 2, figsize=(12, 3.8))
    colors = _colors(conditions)
    for cond in conditions:
        ep = episodes[episodes["condition"] == cond]
        if not len(ep):
            continue
        for metric, ax in zip(("r_task", "distance"), axes):
            m = _binned_mean(ep, metric, edges)
            mean = np.nanmean(m, 0)
            se = np.nanstd(m, 0) / np.sqrt(np.maximum(np.isfinite(m).sum(0), 1))
            ax.plot(mid, mean, color=colors[cond], lw=1.5, label=f"{cond} ({len(m)} seeds)")
            ax.fill_between(mid, mean - se, mean + se, color=colors[cond], alpha=0.15)
    for ax, metric in zip(axes, ("task reward per episode", "distance per episode (m)")):
        ax.set_xlabel("training step")
        ax.set_ylabel(f"{metric}")
        ax.legend(fontsize=7)
    fig.suptitle(f"Learning curves: mean over seeds in {n_bins} step bins (band: standard error)")
    fig.tight_layout()
    return fig


def tradeoff(per_seed, summary, dose: list[str], conditions, x: str = "distance_per_episode", y: str = "damage_per_km",
             model=None) -> plt.Figure:
    """The study's main figure: collision damage per km against driving (distance per episode,
    mean speed), one dot per seed, condition means with 95% bootstrap CIs, and the pure speed
    penalty's dose-response as a line through its conditions' means, in order of x (the curve
    ``study.frontier`` measures against: a risk signal helps only where its condition sits below it)."""
    xs = [x, "mean_speed"] if x != "mean_speed" else [x]
    labels = {"distance_per_episode": "distance per episode (m)", "mean_speed": "mean speed (m/s)",
              "damage_per_km": "collision damage: sum v_impact^2 per km ((m/s)^2/km)"}
    colors = _colors(conditions)
    fig, axes = plt.subplots(1, len(xs), figsize=(6.5 * len(xs), 4.8), squeeze=False)
    for ax, xm in zip(axes[0], xs):
        for c in conditions:
            d = per_seed[per_seed["condition"] == c]
            ax.scatter(d[xm], d[y], s=14, alpha=0.35, color=colors[c])
            if c in summary.index:
                r = summary.loc[c]
                ax.errorbar(r[xm], r[y],
                            xerr=[[r[xm] - r[f"{xm}_mean_ci_low"]], [r[f"{xm}_mean_ci_high"] - r[xm]]],
                            yerr=[[r[y] - r[f"{y}_mean_ci_low"]], [r[f"{y}_mean_ci_high"] - r[y]]],
                            fmt="o", ms=7, color=colors[c], mec="k", capsize=3, label=c)
        pts = sorted((summary.loc[c, xm], summary.loc[c, y]) for c in dose if c in summary.index)
        if len(pts) >= 2:
            ax.plot(*zip(*pts), color="k", lw=1.2, ls="--", label="speed penalty, no information (baseline + constants)")
        if model is not None and xm == "mean_speed" and len(model) and "a" in model:
            from uarl.analysis.dose import model_curve

            fit = model.iloc[0]
            xs = np.linspace(fit["dose_x_low"], fit["dose_x_high"], 100)
            mid, lo, hi = model_curve(fit, xs)
            ax.plot(xs, mid, color="0.3", lw=1.2, ls=":", label=f"fitted speed penalty: y = {np.exp(fit['a']):.3g} v^{fit['b']:.2f}")
            ax.fill_between(xs, lo, hi, color="0.5", alpha=0.15, lw=0)
        ax.set_xlabel(labels.get(xm, xm))
        ax.set_ylabel(labels.get(y, y))
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7, loc="best")
    fig.suptitle("Trade-off: collision damage against driving (dots: seeds; markers: mean over seeds, 95% bootstrap CI)")
    fig.tight_layout()
    return fig


def speed_bin_rates(rates, conditions) -> plt.Figure:
    """Collisions per km driven at each ego speed (pooled over seeds): the comparison at matched speed."""
    colors = _colors(conditions)
    pooled = rates.groupby(["condition", "bin"], observed=True, sort=False)[["km", "collisions"]].sum().reset_index()
    bins = list(dict.fromkeys(rates["bin"]))
    fig, ax = plt.subplots(figsize=(10, 3.8))
    w = 0.8 / max(len(conditions), 1)
    for i, c in enumerate(conditions):
        d = pooled[pooled["condition"] == c].set_index("bin").reindex(bins)
        rate = d["collisions"] / d["km"].where(d["km"] > 0.05)
        ax.bar(np.arange(len(bins)) + i * w, rate, width=w, color=colors[c], label=c)
    ax.set_xticks(np.arange(len(bins)) + 0.4 - w / 2, [b.replace(", ", "-") for b in bins], fontsize=8)
    ax.set_xlabel("ego speed bin (m/s); a collision counts in the bin of its impact speed")
    ax.set_ylabel("collisions per km in the bin")
    ax.legend(fontsize=7, ncol=2)
    ax.set_title("Collision rate at matched speed (bins with < 50 m driven left out)", fontsize=10)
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
    """Fig. 5: the risk signal over the frames of one episode, with camera thumbnails at marked frames.
    Only the frames the estimator scored (``rec["scored"]``; with ``run.risk_every`` > 1 the others
    hold the last value) carry a value on the curve."""
    fig = plt.figure(figsize=(11, 5))
    gs = fig.add_gridspec(2, len(marks), height_ratios=[1.2, 1])
    ax = fig.add_subplot(gs[0, :])
    t = np.arange(len(rec["signal"]))
    scored = np.asarray(rec.get("scored", np.ones(len(t), bool)), dtype=bool)
    ax.plot(t[scored], np.asarray(rec["signal"])[scored], color="tab:purple", lw=1.5, marker=".", ms=3,
            label=f"{estimator} signal (Var), scored frames")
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
