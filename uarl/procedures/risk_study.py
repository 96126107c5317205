"""The risk-signal validity study's rollouts: cheap and direct, before any RL (notebooks 04 and 06).

Roll out policies that get into trouble, log every state with every estimator's signal and the simulator's
ground truth; the computation on those states is ``uarl.analysis.validity`` (re-exported here, so that a
notebook reads the study as one module).

* Policies: ``random`` (uniform actions), ``perturbed_expert`` (the IDM/MOBIL expert with perturbation
  windows of 2-6 s: a held steering drift that takes it out of its lane, or braking disabled so that it runs
  up to whatever is ahead) and a trained agent's final policy (``TrainedPolicy``, 06).
* States: the state in which the policy acts (t = 0 .. T-1); the terminal (crash) frame itself is never a row.
* Each estimator's cost in ms per state (batches of 2, as in a 2-env RL step), measured in the same run.
"""

from __future__ import annotations

import time

import numpy as np
import pandas as pd
from tqdm import tqdm

from uarl import artifacts
from uarl.analysis.validity import (CLIP, GROUND_TRUTH, _Clusters, add_labels, auroc_ranks, auroc_table,  # noqa: F401
                                    draw_difference, draw_table, logistic_gain, rank_correlations, roc_curves, scores)
from uarl.imitation.features import ILFeatures
from uarl.rl import algos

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


