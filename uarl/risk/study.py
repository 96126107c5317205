"""The risk-signal validity study: does a signal predict a collision (or leaving the road) soon?

Cheap and direct, before any RL: roll out policies that get into trouble, log every state
with every estimator's signal and the simulator's ground truth, and ask how well each
signal alone ranks the states that are followed by a collision within k steps.

* Policies: ``random`` (uniform actions) and ``perturbed_expert`` (the IDM/MOBIL expert
  with perturbation windows of 2-6 s: a held steering drift that takes it out of its lane,
  or braking disabled so that it runs up to whatever is ahead).
* States: the state in which the policy acts (t = 0 .. T-1); the terminal (crash) frame
  itself is never a row. Labels: ``collision`` within k means the episode ends in a
  collision and T - t <= k; ``off_road`` likewise.
* Metrics: AUROC and AUPRC of each signal alone (larger = riskier; gap and time to
  collision are negated), with episode-cluster bootstrap 95% intervals (whole episodes
  resampled: the states of one episode are not independent); the AUROC gain of adding an
  uncertainty signal to a logistic model on speed, gap and lateral offset, out-of-fold by
  episode (GroupKFold); each estimator's cost in ms per state (batches of 2, as in a
  2-env RL step), measured in the same run.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import pandas as pd
from tqdm import tqdm

from uarl import artifacts
from uarl.analysis.stats import auroc_ranks
from uarl.rl import algos

GROUND_TRUTH = ("speed", "gap", "ttc", "lateral_offset")
"""Signals from the simulator, evaluated beside the image-based estimators."""
CLIP = {"gap": 100.0, "ttc": 100.0}
"""'Nothing ahead' (inf) becomes this (m, s) in scores and features."""


class PerturbedExpert:
    """The expert with perturbation windows (a held steering drift, or braking disabled)."""

    def __init__(self, rng: np.random.Generator, start_prob: float = 0.06) -> None:
        from uarl.scenario.expert import IDMExpert

        self.expert, self.rng, self.start_prob = IDMExpert(), rng, start_prob
        self.mode, self.left, self.drift = "", 0, 0.0

    def __call__(self, env) -> tuple[np.ndarray, str]:
        a = self.expert(env).copy()
        if self.left == 0 and self.rng.random() < self.start_prob:
            self.mode = str(self.rng.choice(["drift", "no_brake"]))
            self.left = int(self.rng.integers(10, 31))  # 2-6 s at 5 Hz
            self.drift = float(self.rng.choice([-1.0, 1.0]) * self.rng.uniform(0.1, 0.4))
        mode = ""
        if self.left > 0:
            mode = self.mode
            if mode == "drift":
                a[1] = np.clip(a[1] + self.drift, -1, 1)
            else:
                a[0] = max(a[0], 0.5)
            self.left -= 1
        return a, mode


_POLICIES: dict = {}


class TrainedPolicy:
    """A trained agent with its training exploration: Gaussian noise of sd ``noise`` on its
    deterministic action (DDPG, TD3), or its own stochastic policy (SAC; torch's generator,
    seeded per episode by the caller)."""

    def __init__(self, model_path: str, noise: float, rng: np.random.Generator, il_dir: str | None = None,
                 algo: str = "ddpg", previous_action: bool = False, encoder_dtype: str = "float32") -> None:
        """``il_dir``: the run saw the frozen IL features of that IL artifact (``algo.encoder: il_features``);
        ``previous_action``: it also saw its previous action (``algo.previous_action``); ``encoder_dtype``:
        the precision of those features (``algo.encoder_dtype``)."""
        key = (model_path, il_dir, algo, encoder_dtype)
        if key not in _POLICIES:
            import torch

            from uarl.rl.encoder import ILFeatures

            torch.set_num_threads(1)
            _POLICIES[key] = (algos.get(algo).load(model_path, device="cpu"), ILFeatures(il_dir, "cpu", dtype=encoder_dtype)
                                if il_dir else None)
        (self.model, self.encoder), self.noise, self.rng = _POLICIES[key], float(noise), rng
        self.by_noise = algos.get(algo).explores_by_noise
        self.previous_action = bool(previous_action)
        self._prev = np.zeros(2, dtype=np.float32)

    def __call__(self, obs) -> np.ndarray:
        if self.encoder is not None:
            from uarl.rl.encoder import to_features

            obs = to_features(obs, self.encoder)
        if self.previous_action:
            from uarl.rl.encoder import PREVIOUS_ACTION

            obs = {**obs, PREVIOUS_ACTION: self._prev}
        if not self.by_noise:
            a = np.clip(self.model.predict(obs, deterministic=False)[0], -1, 1).astype(np.float32)
        else:
            a = self.model.predict(obs, deterministic=True)[0]
            a = np.clip(a + self.rng.normal(0.0, self.noise, size=a.shape), -1, 1).astype(np.float32)
        self._prev = a
        return a


def _episode(job: tuple) -> dict:
    """One episode of a policy: "random", "perturbed_expert" or (name, model_path, noise, il_dir) of a DDPG run."""
    from uarl.scenario.data import episode_seed
    from uarl.scenario.sim import make_env

    policy, policy_index, map_name, map_index, episode, seed, image_size, env_kwargs = job
    s = episode_seed(seed, 100 * (1 + policy_index) + map_index, episode)
    env = make_env(map_name, image_size, **env_kwargs)
    rng = np.random.default_rng(s)
    obs, info = env.reset(seed=s)
    env.action_space.seed(s)
    actor, label = None, policy
    if isinstance(policy, tuple):
        label, path, noise, il_dir, *agent = policy  # agent: (algorithm, previous_action[, encoder_dtype]), DDPG without
        algo, previous_action, encoder_dtype = (*agent, "float32")[:3] if agent else ("ddpg", False, "float32")
        if algo != "ddpg":
            import torch

            torch.manual_seed(s)  # SAC samples its actions from torch's generator
        actor = TrainedPolicy(path, noise, rng, il_dir, algo, previous_action, encoder_dtype)
    elif policy == "perturbed_expert":
        actor = PerturbedExpert(rng)
    rows, images, done = [], [], False
    while not done:
        if actor is None:
            action, mode = env.action_space.sample(), "random"
        elif isinstance(actor, TrainedPolicy):
            action, mode = actor(obs), "training noise"
        else:
            action, mode = actor(env)
        images.append(obs["image"])
        rows.append({"policy": label, "map": map_name, "episode": episode, "t": len(rows), "speed": info["speed"],
                     "throttle": float(action[0]), "steering": float(action[1]), "perturbation": mode,
                     "gap": info["gap"], "ttc": info["ttc"], "lateral_offset": info["lateral_offset"],
                     "others_in_view": info["others_in_view"]})
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    env.close()
    df = pd.DataFrame(rows)
    df["termination"] = info["termination"]
    df["steps_to_end"] = len(df) - df["t"]
    return {"rows": df, "images": np.asarray(images, dtype=np.uint8)}


def rollouts(policies, maps, episodes_per_map: int, seed: int, image_size: int, env_kwargs: dict,
             workers: int = 0, progress: bool = True, first_index: int = 0) -> tuple[pd.DataFrame, np.ndarray]:
    """Every policy x map x episode, in parallel processes (the order, hence the data, fixed).

    A policy is "random", "perturbed_expert" or ``(name, model_path, noise, il_dir)`` of a trained
    DDPG run (``il_dir`` None, or the IL artifact whose frozen features the run saw) (run those with ``workers=1``: torch in forked workers is not safe).
    Policy i's episodes are seeded with ``first_index + i``.
    """
    from uarl.scenario.data import simulate_in_parallel

    jobs = [(p, first_index + j, m, i, e, seed, image_size, env_kwargs) for j, p in enumerate(policies)
            for i, m in enumerate(maps) for e in range(episodes_per_map)]
    out = simulate_in_parallel(_episode, jobs, workers, "rollouts", progress)
    rows = pd.concat([r["rows"] for r in out], ignore_index=True)
    rows.insert(0, "episode_id", rows.groupby(["policy", "map", "episode"], sort=False).ngroup())
    return rows, np.concatenate([r["images"] for r in out])


def add_labels(rows: pd.DataFrame, horizons) -> pd.DataFrame:
    rows = rows.copy()
    for outcome, end in (("collision", "collision"), ("off_road", "off_road")):
        for k in horizons:
            rows[f"{outcome}_{k}"] = ((rows["termination"] == end) & (rows["steps_to_end"] <= k)).astype(int)
    return rows


def _signal(est, images: np.ndarray, infos: list[dict], seed: int, chunk: int, desc: str, progress: bool) -> np.ndarray:
    import torch

    torch.manual_seed(seed)
    parts = []
    for i in tqdm(range(0, len(images), chunk), desc=desc, disable=not progress, leave=False):
        parts.append(np.asarray(est(images[i : i + chunk], infos[i : i + chunk]).signal, dtype=np.float64))
    return np.concatenate(parts) if parts else np.zeros(0)


def compute_signals(estimators: dict, images: np.ndarray, infos: list[dict], seed: int, chunk: int = 128,
                    progress: bool = True) -> dict[str, np.ndarray]:
    """Every estimator's raw signal on every state (torch seeded with ``seed`` before each estimator)."""
    return {name: _signal(est, images, infos, seed, chunk, name, progress) for name, est in estimators.items()}


def draw_seed(seed: int, draw: int) -> int:
    """torch's seed for draw ``draw`` of a stochastic signal: draw 0 is ``compute_signals``' (``seed``), every
    other draw a seed of its own derived from (seed, draw)."""
    return int(seed) if draw == 0 else int(np.random.SeedSequence([int(seed), int(draw)]).generate_state(1, np.uint64)[0] >> 1)


def compute_signal_draws(estimators: dict, images: np.ndarray, infos: list[dict], seed: int, draws: int,
                         first: dict[str, np.ndarray] | None = None, chunk: int = 128,
                         progress: bool = True) -> dict[str, np.ndarray]:
    """(draws, states) of every stochastic estimator (``Estimator.stochastic``): draw d with torch seeded by
    ``draw_seed(seed, d)``; draw 0 is taken from ``first`` (``compute_signals``' output) where given."""
    out = {}
    for name, est in estimators.items():
        if not getattr(est, "stochastic", False):
            continue
        rows = [first[name] if (d == 0 and first is not None) else
                _signal(est, images, infos, draw_seed(seed, d), chunk, f"{name} draw {d}", progress) for d in range(draws)]
        out[name] = np.stack(rows) if rows else np.zeros((0, len(images)))
    return out


def save_draws(path, draws: dict[str, np.ndarray]) -> None:
    """The draws as a gzipped CSV, one column ``<signal>__<draw>`` per draw (byte-stable: no mtime)."""
    frame = pd.DataFrame({f"{name}__{d}": v[d] for name, v in draws.items() for d in range(len(v))})
    with artifacts.atomic_path(path) as tmp:
        frame.to_csv(tmp, index=False, float_format="%.6g", compression={"method": "gzip", "mtime": 0})


def load_draws(path) -> dict[str, np.ndarray]:
    frame = pd.read_csv(path)
    names = list(dict.fromkeys(c.rsplit("__", 1)[0] for c in frame.columns))
    return {n: np.stack([frame[c].to_numpy(float) for c in frame.columns if c.rsplit("__", 1)[0] == n]) for n in names}


def draw_table(rows: pd.DataFrame, draws: dict[str, np.ndarray], horizons, folds: int | None = None) -> pd.DataFrame:
    """One row per stochastic signal x outcome x k (all states): its AUROC over the draws (mean, sd, range), the
    mean Spearman correlation between two draws on the same states (how alike two draws order them), and with
    ``folds``, its AUROC gain over speed + gap + lateral offset (``logistic_gain``'s point estimate) per draw
    (mean, sd)."""
    from scipy.stats import spearmanr

    groups = rows["episode_id"].to_numpy()
    folds = min(folds, len(np.unique(groups))) if folds else None
    base = _features(rows)
    out = []
    for outcome in ("collision", "off_road"):
        for k in horizons:
            y = rows[f"{outcome}_{k}"].to_numpy()
            fit = folds is not None and folds >= 2 and 0 < y.sum() < len(y)
            p0 = _oof(base, y, groups, folds) if fit else None
            for name, D in draws.items():
                K = len(D)
                a = np.array([auroc_ranks(y, D[d]) for d in range(K)])
                row = {"signal": name, "outcome": outcome, "k": k, "draws": K, "auroc_mean": float(np.mean(a)),
                       "auroc_sd": float(np.std(a, ddof=1)) if K > 1 else float("nan"),
                       "auroc_min": float(np.min(a)), "auroc_max": float(np.max(a))}
                if folds is not None:
                    gains = []
                    for d in range(K) if fit else ():
                        p1, ok = _oof_with(base, D[d], y, groups, folds, p0)
                        gains.append(_auc(y[ok], p1[ok]) - _auc(y[ok], p0[ok]))
                    row["gain_mean"] = float(np.mean(gains)) if gains else float("nan")
                    row["gain_sd"] = float(np.std(gains, ddof=1)) if len(gains) > 1 else float("nan")
                out.append(row)
    rho = {n: [spearmanr(D[i], D[j]).statistic for i in range(len(D)) for j in range(i + 1, len(D))] for n, D in draws.items()}
    frame = pd.DataFrame(out)
    if len(frame):
        frame["spearman_between_draws"] = [float(np.mean(rho[n])) if rho[n] else float("nan") for n in frame["signal"]]
        frame["positives"] = [int(rows[f"{o}_{k}"].sum()) for o, k in zip(frame["outcome"], frame["k"])]
        frame["states"] = len(rows)
    return frame.sort_values(["signal", "outcome", "k"], kind="stable").reset_index(drop=True)


def draw_difference(rows: pd.DataFrame, draws: dict[str, np.ndarray], horizons, n_boot: int, seed: int,
                    reference: str | None = None) -> pd.DataFrame:
    """Each stochastic signal's draw-averaged AUROC minus ``reference``'s (default: the first one), with a 95%
    interval from a two-level bootstrap: whole episodes resampled, and each signal's draws resampled with
    replacement (so the masks' noise is in the interval, not only the states'). Percentile interval of
    ``n_boot`` replicates; NaN where a resample has no positive."""
    if not draws:
        return pd.DataFrame()
    reference = reference if reference is not None else next(iter(draws))
    if reference not in draws:
        raise ValueError(f"reference={reference!r}: not a stochastic signal with draws; allowed {sorted(draws)}")
    clusters = _Clusters.of(rows["episode_id"].to_numpy())
    out = []
    for outcome in ("collision", "off_road"):
        for k in horizons:
            y = rows[f"{outcome}_{k}"].to_numpy()
            rng = np.random.default_rng([seed, k, outcome == "collision", 0xD4])
            boots = [clusters.resample(rng) for _ in range(n_boot)]
            auc = {n: np.array([[auroc_ranks(y[b], D[d][b]) for d in range(len(D))] for b in boots]) for n, D in draws.items()}
            point = {n: float(np.mean([auroc_ranks(y, d) for d in D])) for n, D in draws.items()}
            pick = {n: rng.integers(len(D), size=(n_boot, len(D))) for n, D in draws.items()}
            mean_rep = {n: np.take_along_axis(auc[n], pick[n], axis=1).mean(1) for n in draws}
            for name in draws:
                if name == reference:
                    continue
                lo, hi = _ci(list(mean_rep[name] - mean_rep[reference]))
                out.append({"signal": name, "vs": reference, "outcome": outcome, "k": k, "draws": len(draws[name]),
                            "draws_vs": len(draws[reference]), "auroc": point[name], "auroc_vs": point[reference],
                            "diff": point[name] - point[reference], "diff_lo": lo, "diff_hi": hi})
    return pd.DataFrame(out)


def cost_ms_per_state(estimators: dict, images: np.ndarray, infos: list[dict], calls: int, batch: int = 2) -> dict[str, float]:
    """CPU ms per state of each estimator on batches of ``batch`` states, interleaved in one loop,
    with one torch thread (the calling thread's CPU time, where one-thread torch computes: what a
    one-thread RL worker pays; not wall time, which other processes inflate, nor the process's
    CPU time, which the notebook's other threads inflate)."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        rng = np.random.default_rng(0)
        times = {n: 0.0 for n in estimators}
        for n, est in estimators.items():  # warm-up
            est(images[:batch], infos[:batch])
        for _ in range(calls):
            idx = rng.integers(len(images), size=batch)
            for n, est in estimators.items():
                t = time.thread_time()
                est(images[idx], [infos[i] for i in idx])
                times[n] += time.thread_time() - t
    finally:
        torch.set_num_threads(threads)
    return {n: 1000 * t / (calls * batch) for n, t in times.items()}


def scores(rows: pd.DataFrame, signals: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Each signal as a score where larger = riskier."""
    out = {name: np.asarray(v, dtype=np.float64) for name, v in signals.items()}
    out["speed"] = rows["speed"].to_numpy(float)
    out["gap"] = -np.minimum(rows["gap"].to_numpy(float), CLIP["gap"])
    out["ttc"] = -np.minimum(rows["ttc"].to_numpy(float), CLIP["ttc"])
    out["lateral_offset"] = np.abs(rows["lateral_offset"].to_numpy(float))
    return out


@dataclass
class _Clusters:
    index: list[np.ndarray]

    @classmethod
    def of(cls, episode_id: np.ndarray) -> "_Clusters":
        order = np.argsort(episode_id, kind="stable")
        _, starts = np.unique(episode_id[order], return_index=True)
        return cls(np.split(order, starts[1:]))

    def resample(self, rng: np.random.Generator) -> np.ndarray:
        pick = rng.integers(len(self.index), size=len(self.index))
        return np.concatenate([self.index[i] for i in pick])


def _auc(y, s) -> float:
    from sklearn.metrics import roc_auc_score

    return float(roc_auc_score(y, s)) if 0 < y.sum() < len(y) else float("nan")


def _ap(y, s) -> float:
    from sklearn.metrics import average_precision_score

    return float(average_precision_score(y, s)) if 0 < y.sum() < len(y) else float("nan")


def _ci(reps: list[float]) -> tuple[float, float]:
    r = np.asarray(reps, dtype=float)
    r = r[np.isfinite(r)]
    return (float(np.quantile(r, 0.025)), float(np.quantile(r, 0.975))) if len(r) >= 10 else (np.nan, np.nan)


def auroc_table(rows: pd.DataFrame, score: dict[str, np.ndarray], horizons, n_boot: int, seed: int,
                cost: dict[str, float], subsets: dict[str, np.ndarray]) -> pd.DataFrame:
    """One row per subset x signal x outcome x k: AUROC with its cluster-bootstrap CI, AUPRC, cost."""
    out = []
    for subset, mask in subsets.items():
        sub = rows[mask]
        clusters = _Clusters.of(sub["episode_id"].to_numpy())
        for outcome in ("collision", "off_road"):
            for k in horizons:
                y = sub[f"{outcome}_{k}"].to_numpy()
                rng = np.random.default_rng([seed, k, outcome == "collision"])
                boots = [clusters.resample(rng) for _ in range(n_boot)]
                for name, s_all in score.items():
                    s = s_all[mask]
                    lo, hi = _ci([_auc(y[b], s[b]) for b in boots])
                    out.append({"subset": subset, "signal": name, "outcome": outcome, "k": k, "auroc": _auc(y, s),
                                "auroc_lo": lo, "auroc_hi": hi, "auprc": _ap(y, s), "base_rate": float(y.mean()),
                                "positives": int(y.sum()), "states": int(len(y)), "episodes": len(clusters.index),
                                "ms_per_state": cost.get(name, 0.0)})
    return pd.DataFrame(out)


def _features(rows: pd.DataFrame) -> np.ndarray:
    return np.column_stack([rows["speed"].to_numpy(float), np.minimum(rows["gap"].to_numpy(float), CLIP["gap"]),
                            np.abs(rows["lateral_offset"].to_numpy(float))])


def _oof(X: np.ndarray, y: np.ndarray, groups: np.ndarray, folds: int) -> np.ndarray:
    from sklearn.linear_model import LogisticRegression
    from sklearn.model_selection import GroupKFold
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    p = np.full(len(y), np.nan)
    for train, test in GroupKFold(n_splits=folds).split(X, y, groups):
        if y[train].min() == y[train].max():
            continue
        model = make_pipeline(StandardScaler(), LogisticRegression(max_iter=1000))
        model.fit(X[train], y[train])
        p[test] = model.predict_proba(X[test])[:, 1]
    return p


def _oof_with(base: np.ndarray, sig, y: np.ndarray, groups: np.ndarray, folds: int, p0: np.ndarray):
    """Out-of-fold predictions with ``sig`` added to the base features, and the states both models predict."""
    p1 = _oof(np.column_stack([base, np.asarray(sig, float)]), y, groups, folds)
    return p1, np.isfinite(p0) & np.isfinite(p1)


def logistic_gain(rows: pd.DataFrame, signals: dict[str, np.ndarray], horizons, folds: int, n_boot: int, seed: int) -> pd.DataFrame:
    """AUROC of speed + gap + |lateral offset| with and without each uncertainty signal (out of fold by episode)."""
    base = _features(rows)
    groups = rows["episode_id"].to_numpy()
    folds = min(folds, len(np.unique(groups)))
    clusters = _Clusters.of(groups)
    out = []
    for outcome in ("collision", "off_road"):
        for k in horizons:
            y = rows[f"{outcome}_{k}"].to_numpy()
            if not 0 < y.sum() < len(y) or folds < 2:
                for name in signals:
                    out.append({"signal": name, "outcome": outcome, "k": k, "auroc_base": np.nan, "auroc_with": np.nan,
                                "gain": np.nan, "gain_lo": np.nan, "gain_hi": np.nan})
                continue
            p0 = _oof(base, y, groups, folds)
            rng = np.random.default_rng([seed, k, 7])
            boots = [clusters.resample(rng) for _ in range(n_boot)]
            for name, sig in signals.items():
                p1, ok = _oof_with(base, sig, y, groups, folds, p0)
                a0, a1 = _auc(y[ok], p0[ok]), _auc(y[ok], p1[ok])
                reps = []
                for b in boots:
                    b = b[ok[b]]
                    reps.append(_auc(y[b], p1[b]) - _auc(y[b], p0[b]))
                lo, hi = _ci(reps)
                out.append({"signal": name, "outcome": outcome, "k": k, "auroc_base": a0, "auroc_with": a1,
                            "gain": a1 - a0, "gain_lo": lo, "gain_hi": hi})
    return pd.DataFrame(out)


def rank_correlations(rows: pd.DataFrame, signals: dict[str, np.ndarray]) -> pd.DataFrame:
    """Spearman's rank correlation of every pair of signals on the same states (image signals as
    computed; speed, gap and time to collision as scored, ``CLIP``-ed): which signals order the states
    alike (e.g. a single-pass density against MC-dropout's variance). A signal constant on these states
    has no rank: its row is NaN."""
    score = scores(rows, signals)
    return pd.DataFrame(score).corr(method="spearman")


def roc_curves(rows: pd.DataFrame, score: dict[str, np.ndarray], outcome: str, k: int) -> dict[str, tuple]:
    from sklearn.metrics import roc_curve

    y = rows[f"{outcome}_{k}"].to_numpy()
    if not 0 < y.sum() < len(y):
        return {}
    return {name: roc_curve(y, s)[:2] for name, s in score.items()}
