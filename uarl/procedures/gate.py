"""The uncertainty as a safety gate at deployment: no training, only the final policies.

Hoel et al. (2020) fall back to a safe action while an ensemble's spread is high. Here a final policy drives
the fixed evaluation episodes (``uarl.rl.competence``); while a signal of the current state exceeds a
threshold its action is replaced by braking (throttle at its minimum, its steering kept). Signals
(``SIGNALS``): the IL network's MC-dropout risk factor (``mc_dropout``: the paper's, ``tanh(sqrt(Var))``),
the speed alone (``speed``: the placebo: braking when fast), the ground-truth time-to-collision risk
(``oracle``: the positive control) and, where the IL training states are here, the single-pass Mahalanobis
signal (``mahalanobis``). Each signal's thresholds are set on the ungated policy's own states so that
every gate fires on the same share of those states (``shares``; ``threshold``: states are ordered by the signal,
ties broken by speed, so that a signal that is 0 on most states, as the oracle's is, still fires on the share
asked for, its faster states first); the share it then fires on while gated is reported beside. Outcomes per
(signal, share): collisions and damage (the sum of v_impact^2) per km,
distance per episode, success rate (``competence.success``). A signal helps only where its curve of damage
per km against distance lies below the speed gate's.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from tqdm import tqdm

from uarl import artifacts
from uarl.imitation import MC_N, MC_P
from uarl.rl.competence import evaluate, success

SIGNALS = {"speed": None, "mc_dropout": {"p": MC_P, "N": MC_N}, "oracle": {}, "mahalanobis": {}}
"""Each gate signal and the parameters of its risk estimator (``uarl.risk.estimators``; None: the speed alone)."""
BRAKE = -1.0
"""The action's throttle while the gate fires (full braking; the steering is the policy's)."""


class Signal:
    """``signal(obs, info) -> float`` for one state (its image, speed and the simulator's info)."""

    def __init__(self, name: str, ctx=None, seed: int = 0) -> None:
        if name not in SIGNALS:
            raise ValueError(f"signal={name!r}: allowed {list(SIGNALS)}")
        self.name, self.estimator = name, None
        if SIGNALS[name] is not None:
            from uarl.risk.estimators import build
            from uarl.rl.crn import private

            params = SIGNALS[name]
            # its dropout masks from a stream of its own: the policy's deterministic actions never depend on them
            self.estimator = private(build(name, dict(params), ctx), seed)

    def __call__(self, obs, info) -> float:
        if self.name == "speed":
            return float(obs["speed"][0])
        return float(np.asarray(self.estimator(obs["image"][None], [info]).g)[0])


NEVER = (np.inf, np.inf)
"""The threshold of a gate that never fires."""


def threshold(values, speeds, share: float) -> tuple[float, float]:
    """The (signal, speed) pair above which ``round(share * n)`` of the ``n`` states lie, ordered by the signal and,
    among equal signals, by speed (``Gate`` fires on (signal, speed) > threshold, compared in that order)."""
    values, speeds = np.asarray(values, dtype=np.float64), np.asarray(speeds, dtype=np.float64)
    n, k = len(values), int(round(share * len(values)))
    if k <= 0:
        return NEVER
    if k >= n:
        return (-np.inf, -np.inf)
    i = np.lexsort((speeds, values))[n - k - 1]
    return (float(values[i]), float(speeds[i]))


class Gate:
    """Brakes (throttle ``BRAKE``, the steering kept) while (signal, speed) > ``threshold`` (the signal first, the
    speed breaking its ties); keeps every state's signal value and speed and counts the steps it fired
    (``competence.evaluate``'s ``gate``)."""

    def __init__(self, signal: Signal, threshold: tuple[float, float] = NEVER) -> None:
        self.signal, self.threshold, self.values, self.speeds, self.fired = signal, tuple(map(float, threshold)), [], [], 0

    def __call__(self, obs, info, action):
        v, speed = self.signal(obs, info), float(obs["speed"][0])
        self.values.append(v)
        self.speeds.append(speed)
        if (v, speed) > self.threshold:
            action = np.array(action, dtype=np.float32, copy=True)
            action[0] = BRAKE
            self.fired += 1
        return action


class Recorder:
    """A gate that never fires: keeps every signal's value of each state, and its speed (the ungated drive,
    on whose states every gate's threshold is set)."""

    fired = 0

    def __init__(self, signals: dict) -> None:
        self.signals, self.values, self.speeds = signals, {n: [] for n in signals}, []

    def __call__(self, obs, info, action):
        for n, sig in self.signals.items():
            self.values[n].append(sig(obs, info))
        self.speeds.append(float(obs["speed"][0]))
        return action


def drive(policy, signal: Signal, maps, episodes_per_map: int, image_size: int, env_kwargs: dict,
          threshold: tuple[float, float] = NEVER) -> pd.DataFrame:
    """``policy`` on the fixed evaluation episodes (``competence.evaluate``), braking while (signal, speed) >
    ``threshold``: one row per episode (with ``fired``)."""
    return evaluate(policy, maps, episodes_per_map, image_size, env_kwargs, gate=Gate(signal, threshold))


def outcomes(episodes: pd.DataFrame) -> dict:
    """The gate's outcomes on a set of episodes: rates, and the totals they are made of (``km``, ``collisions``,
    ``damage``, ``steps``, ``fired``), so that several policies' rows pool (``pooled``)."""
    km = max(float(episodes["distance"].clip(lower=0).sum()), 1e-9) / 1000.0
    ok = success(episodes)
    return {"episodes": len(episodes), "collisions_per_km": float(episodes["collision"].sum()) / km,
            "damage_per_km": float(episodes["cost"].sum()) / km, "distance_per_episode": float(episodes["distance"].mean()),
            "success_rate": float(ok.mean()), "off_road_rate": float(episodes["off_road"].mean()),
            "fired_share": float(episodes["fired"].sum()) / max(int(episodes["steps"].sum()), 1),
            "km": km, "collisions": int(episodes["collision"].sum()), "damage": float(episodes["cost"].sum()),
            "successes": int(ok.sum()), "steps": int(episodes["steps"].sum()),
            "fired": int(episodes["fired"].sum())}


def sweep(policy, signals: dict, shares, maps, episodes_per_map: int, image_size: int, env_kwargs: dict,
          progress: bool = True) -> pd.DataFrame:
    """Every signal's gate at every share: one row per (signal, share), share 0 the ungated policy. The ungated
    policy drives once, every signal read on its states; each gate's thresholds are set on those states."""
    shares = sorted(float(s) for s in shares)
    if not shares or shares[0] <= 0 or shares[-1] >= 1:
        raise ValueError(f"shares={shares}: give shares of states in (0, 1) for the gates to fire on")
    bar = tqdm(total=1 + len(signals) * len(shares), desc=f"deployment gates ({policy.name})", unit="drive",
               disable=not progress)
    recorder = Recorder(signals)
    ungated = outcomes(evaluate(policy, maps, episodes_per_map, image_size, env_kwargs, gate=recorder))
    bar.update()
    speeds, rows = np.asarray(recorder.speeds, dtype=np.float64), []
    for name, sig in signals.items():
        values = np.asarray(recorder.values[name], dtype=np.float64)
        rows.append({"signal": name, "share": 0.0, "threshold": np.inf, "threshold_speed": np.inf, **ungated})
        for q in shares:
            thr = threshold(values, speeds, q)
            gated = drive(policy, sig, maps, episodes_per_map, image_size, env_kwargs, threshold=thr)
            rows.append({"signal": name, "share": q, "threshold": thr[0], "threshold_speed": thr[1], **outcomes(gated)})
            bar.update()
    bar.close()
    return pd.DataFrame(rows)


TOTALS = ["episodes", "km", "collisions", "damage", "successes", "steps", "fired"]


def pooled(table: pd.DataFrame) -> pd.DataFrame:
    """Every policy's rows of one (signal, share) pooled: the rates of the summed totals (``outcomes``), the distance
    per episode over all episodes, and ``policies``, how many were pooled."""
    g = table.groupby(["signal", "share"], sort=False)
    t = g[TOTALS].sum()
    out = pd.DataFrame({"policies": g.size(), "episodes": t["episodes"],
                        "collisions_per_km": t["collisions"] / t["km"], "damage_per_km": t["damage"] / t["km"],
                        "distance_per_episode": 1000.0 * t["km"] / t["episodes"],
                        "success_rate": t["successes"] / t["episodes"], "fired_share": t["fired"] / t["steps"]})
    return out.reset_index()


def versus_speed(table: pd.DataFrame, level: float = 0.95) -> pd.DataFrame:
    """Each signal's gate against the speed gate at the same share, paired by policy: the mean difference (signal
    minus speed) in damage per km and in distance per episode, with their t-intervals (``level``). A signal helps
    where its damage is lower at no less distance."""
    from uarl.analysis.stats import t_interval

    if "speed" not in set(table["signal"]):
        raise ValueError("versus_speed: the table has no speed gate to compare with")
    key = ["policy", "share"]
    speed = table[table["signal"] == "speed"].set_index(key)
    rows = []
    for (name, q), g in table[(table["signal"] != "speed") & (table["share"] > 0)].groupby(["signal", "share"], sort=False):
        g = g.set_index(key)
        row = {"signal": name, "share": q, "policies": len(g)}
        for col in ("damage_per_km", "distance_per_episode"):
            d = (g[col] - speed.loc[g.index, col]).to_numpy(dtype=np.float64)
            lo, hi = t_interval(d, level) if len(d) >= 2 else (np.nan, np.nan)
            row |= {f"{col}_diff": float(d.mean()), f"{col}_lo": lo, f"{col}_hi": hi}
        rows.append(row)
    return pd.DataFrame(rows)


def plot(table: pd.DataFrame, path, title: str = "") -> None:
    """Left: damage per km against distance per episode, one curve per signal from the ungated policy (share 0)
    through each firing share, every policy's rows pooled (``pooled``). Right, where there are several policies:
    each signal's damage per km minus the speed gate's at the same share, paired by policy, with its 95%
    t-interval (``versus_speed``): below 0, less damage than braking when fast."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    style = {"speed": ("k", "--"), "mc_dropout": ("#e76f51", "-"), "oracle": ("#d62828", ":"), "mahalanobis": ("#2a9d8f", "-.")}
    paired = table["policy"].nunique() > 2 and "speed" in set(table["signal"])
    fig, axes = plt.subplots(1, 2 if paired else 1, figsize=(11.5 if paired else 6.5, 4.6), squeeze=False)
    ax = axes[0, 0]
    for name, g in pooled(table).groupby("signal", sort=False):
        g = g.sort_values("share")
        c, ls = style.get(name, ("grey", "-"))
        ax.plot(g["distance_per_episode"], g["damage_per_km"], color=c, ls=ls, lw=2, marker="o", ms=4, label=name)
        for _, r in g[g["share"] > 0].iterrows():
            ax.annotate(f"{r['share']:g}", (r["distance_per_episode"], r["damage_per_km"]), fontsize=7, color=c,
                        xytext=(3, 3), textcoords="offset points")
    n = table["policy"].nunique()
    ax.set(xlabel="distance per episode (m)", ylabel="collision damage per km (sum of v_impact^2 / km)",
           title="every gate from the ungated policy (top right) on; labels: share fired on" + (f"\n({n} policies pooled)" if n > 1 else ""))
    ax.title.set_fontsize(9)
    ax.legend(fontsize=8)
    if paired:
        ax = axes[0, 1]
        v = versus_speed(table)
        names = list(dict.fromkeys(v["signal"]))
        for i, (name, g) in enumerate(v.groupby("signal", sort=False)):
            x = g["share"].to_numpy() * (1 + 0.06 * (i - (len(names) - 1) / 2))
            y = g["damage_per_km_diff"].to_numpy()
            err = [y - g["damage_per_km_lo"].to_numpy(), g["damage_per_km_hi"].to_numpy() - y]
            ax.errorbar(x, y, yerr=err, color=style.get(name, ("grey",))[0], marker="o", ms=4, capsize=3, lw=1.2, label=name)
        ax.axhline(0, color="k", ls="--", lw=1, label="the speed gate")
        ax.set_xscale("log")
        ax.set_xticks(sorted(v["share"].unique()), [f"{q:g}" for q in sorted(v["share"].unique())])
        ax.minorticks_off()
        ax.set(xlabel="share of the ungated policy's states the gate fires on",
               ylabel="damage per km minus the speed gate's",
               title=f"against the speed gate at the same share, paired by policy\n(mean and 95% t-interval over {n} policies)")
        ax.title.set_fontsize(9)
        ax.legend(fontsize=8)
    fig.suptitle(title or "Deployment gates: brake while the signal is high", fontsize=10)
    artifacts.write_figure(fig, path)
