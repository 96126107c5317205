"""Competence: every policy driven the same way on the same fixed evaluation episodes.

A policy (the IDM/MOBIL expert, the IL network's steering with a speed controller, a uniformly
random policy, or a trained agent's final policy without exploration noise) drives
``episodes_per_map`` episodes on each map; episode ``e`` of map ``m`` starts from the env seed
``EVAL_SEED + e`` on every map and for every policy, so all policies meet the same starts,
traffic and parked cars (the simulator is deterministic given its seed and the actions).

One row per episode (``evaluate``): ``policy, map, episode, env_seed, steps, distance,
termination, limit, off_road, collision, impact_speed, mean_speed, cost`` where ``limit`` = the
episode reached the distance or the time limit and ``cost`` the safe-RL collision cost
``v_impact^2 1[collision]`` (``info["cost"]`` of ``uarl.rl.reward``). ``summarise`` gives the
competence table's columns per (policy, map): ``episodes, distance_per_episode, success_rate, limit_rate,
distance_limit_rate, off_road_rate, collision_rate, mean_speed, cost_per_episode``
(``distance_limit_rate``: the share that reached the distance limit; a policy that stands still
reaches the time limit, never the distance; ``success_rate``: the competence rule's, ``success``).
"""

from __future__ import annotations

import collections
from typing import Callable, Iterable

import numpy as np
import pandas as pd
from tqdm import tqdm

from uarl import artifacts, encoders, records
from uarl.artifacts import ArtifactError

EVAL_SEED = 900_000
"""Env seed of evaluation episode 0 (disjoint from every training seed: those are drawn by SB3 from the run seed)."""
IL_TARGET_SPEED = 8.0
"""[m/s] the IL policy's speed controller target (the expert's mean speed on the training maps is ~8.0)."""
EPISODE_COLUMNS = ["policy", "map", "episode", "env_seed", "steps", "distance", "termination", "limit", "off_road",
                   "collision", "impact_speed", "mean_speed", "cost"]
TABLE_COLUMNS = ["policy", "map", "episodes", "distance_per_episode", "success_rate", "limit_rate", "distance_limit_rate",
                 "off_road_rate", "collision_rate", "mean_speed", "cost_per_episode"]
SUCCESS_DISTANCE = 150.0
"""[m] An episode *succeeds* (``results/tuning/RULE.md``, version 2) when it ends at the time or distance limit,
without a collision or leaving the road, having driven at least this far: half of what the expert drives on
every map (295-301 m in the 40 s of an evaluation episode), so that a car that parks until the time limit
(``limit`` alone counts it) does not succeed, while one at half the expert's pace does."""


# --------------------------------------------------------------------------------------
# Policies: ``policy.reset(env_seed)`` then ``policy(obs, env) -> action``
# --------------------------------------------------------------------------------------
class ExpertPolicy:
    """The IDM/MOBIL expert that made the demonstrations (privileged: it reads the simulator)."""

    name = "expert"

    def __init__(self) -> None:
        from uarl.scenario.expert import IDMExpert

        self._expert = IDMExpert()

    def reset(self, env_seed: int) -> None:
        pass

    def __call__(self, obs, env) -> np.ndarray:
        return self._expert(env)


class RandomPolicy:
    """Uniform actions in [-1, 1]^2, drawn from a generator seeded by the episode."""

    name = "random"

    def reset(self, env_seed: int) -> None:
        self._rng = np.random.default_rng([env_seed, 0x5A4D])

    def __call__(self, obs, env) -> np.ndarray:
        return self._rng.uniform(-1.0, 1.0, size=2).astype(np.float32)


class ILPolicy:
    """The IL network's steering (member 0, dropout off) and a proportional speed controller to
    ``IL_TARGET_SPEED``: what imitation alone gives, before any RL."""

    name = "il"

    def __init__(self, il_dir, device: str = "cpu", target_speed: float = IL_TARGET_SPEED, gain: float = 0.5) -> None:
        import torch

        from uarl.imitation.train import load_member

        self.model = load_member(il_dir, 0, device=device)[0].eval()
        self.device, self.target, self.gain, self._torch = device, float(target_speed), float(gain), torch

    def reset(self, env_seed: int) -> None:
        pass

    def __call__(self, obs, env) -> np.ndarray:
        torch = self._torch
        with torch.inference_mode():
            x = torch.from_numpy(np.ascontiguousarray(obs["image"][None])).to(self.device).float().div_(255.0)
            steer = float(self.model(x).reshape(-1)[0])
        throttle = self.gain * (self.target - float(obs["speed"][0]))
        return np.clip(np.array([throttle, steer], dtype=np.float32), -1.0, 1.0)


class AgentPolicy:
    """A trained agent's deterministic policy (no exploration noise) on the observation it was
    trained with: IL features in place of the image (``encoder``), its previous action if it had it."""

    def __init__(self, model, name: str, encoder=None, previous_action: bool = False, view: str = "il_features",
                 history: int = 1, affordances: str = "ego") -> None:
        """``view``: the run's ``algo.encoder`` (``perception``: ``encoder`` reads the affordances from the frame
        and the speed; ``privileged``: the simulator's, the reference); ``history``: its ``algo.history``."""
        self.model, self.name, self.encoder, self.previous_action, self.view = model, name, encoder, previous_action, view
        self.history = int(history)
        self.affordances = affordances  # privileged: the set the simulator labels (``perception.affordances``)
        self._view = encoders.get(view)  # looked up once, not at every step

    def reset(self, env_seed: int) -> None:
        self._prev = np.zeros(2, dtype=np.float32)
        self._hist = None

    def __call__(self, obs, env) -> np.ndarray:
        from uarl.rl.encoder import AFFORDANCES, PREVIOUS_ACTION, to_features

        view = self._view
        if view.affordances and not view.simulator:  # read from the frame by the frozen network
            o = {"speed": obs["speed"], AFFORDANCES: self.encoder(obs["image"][None], obs["speed"][None])[0]}
        elif view.simulator:
            from uarl.scenario.affordances import affordances

            o = {"speed": obs["speed"], AFFORDANCES: affordances(env, self.affordances)}
        else:
            o = to_features(obs, self.encoder) if self.encoder is not None else dict(obs)
        if self.history > 1:  # as AffordanceHistory builds it: the episode's first vector stands in for earlier ones
            v = o[AFFORDANCES]
            self._hist = np.repeat(v[None], self.history, axis=0) if self._hist is None else \
                np.concatenate([self._hist[1:], v[None]])
            o[AFFORDANCES] = self._hist.reshape(-1).copy()
        if self.previous_action:
            o[PREVIOUS_ACTION] = self._prev
        action, _ = self.model.predict(o, deterministic=True)
        self._prev = np.clip(np.asarray(action, dtype=np.float32).reshape(2), -1.0, 1.0)
        return self._prev


# --------------------------------------------------------------------------------------
# Evaluation
# --------------------------------------------------------------------------------------
def env_seeds(episodes_per_map: int) -> list[int]:
    return [EVAL_SEED + e for e in range(int(episodes_per_map))]


def evaluate(policy, maps: Iterable[str], episodes_per_map: int, image_size: int, env_kwargs: dict,
             progress: Callable | None = None, gate=None, anatomy: bool = False) -> pd.DataFrame:
    """``policy`` on ``episodes_per_map`` fixed episodes of every map: one row per episode. ``gate``
    (``uarl.procedures.gate.Gate``): ``gate(obs, info, action) -> action`` may override each action, and the rows gain
    ``fired``, the steps it did. ``anatomy``: the rows gain ``ANATOMY_COLUMNS``, how each episode ended (the
    nearest object's place, ``TownEnv.hit_geometry``, and the last ``ANATOMY_STEPS`` actions' braking)."""
    from uarl.scenario.sim import make_env

    if int(episodes_per_map) < 1:
        raise ValueError(f"episodes_per_map={episodes_per_map!r}: give at least 1 evaluation episode per map")
    rows = []
    for m in maps:
        env = make_env(m, image_size, **env_kwargs)
        try:
            for e, seed in enumerate(env_seeds(episodes_per_map)):
                obs, info = env.reset(seed=seed)
                policy.reset(seed)
                done, steps, speed_sum, fired = False, 0, 0.0, gate.fired if gate is not None else 0
                last = collections.deque(maxlen=ANATOMY_STEPS)
                while not done:
                    action = policy(obs, env)
                    if gate is not None:
                        action = gate(obs, info, action)
                    obs, _, term, trunc, info = env.step(action)
                    done, steps, speed_sum = term or trunc, steps + 1, speed_sum + info["speed"]
                    if anatomy:
                        last.append((float(np.asarray(action)[0]), info["speed"]))
                collided = info["termination"] == "collision"
                rows.append({"policy": policy.name, "map": m, "episode": e, "env_seed": seed, "steps": steps,
                             "distance": info["distance"], "termination": info["termination"],
                             "limit": info["termination"] in ("distance", "time"), "off_road": info["termination"] == "off_road",
                             "collision": collided, "impact_speed": info["impact_speed"] if collided else np.nan,
                             "mean_speed": speed_sum / steps, "cost": info["impact_speed"] ** 2 if collided else 0.0,
                             **({"fired": gate.fired - fired} if gate is not None else {}),
                             **(_anatomy(env.unwrapped, last, collided) if anatomy else {})})
                if progress is not None:
                    progress()
        finally:
            env.close()
    return pd.DataFrame(rows, columns=EPISODE_COLUMNS + (["fired"] if gate is not None else [])
                        + (ANATOMY_COLUMNS if anatomy else []))


ANATOMY_STEPS = 5
"""Policy steps (1 s at 5 Hz) before an episode's end that ``evaluate(anatomy=True)`` describes."""
ANATOMY_COLUMNS = ["hit_forward", "hit_lateral", "hit_speed", "hit_where", "braking_steps", "speed_before"]
"""``hit_*``: ``TownEnv.hit_geometry`` on a collision (NaN / "" otherwise); ``braking_steps``: how many of the
last ``ANATOMY_STEPS`` actions braked (throttle < 0); ``speed_before``: the speed ``ANATOMY_STEPS`` steps before
the end (m/s; the first step's when the episode was shorter)."""


def _anatomy(town, last, collided: bool) -> dict:
    hit = town.hit_geometry() if collided else dict(town.NO_HIT)
    return {**hit, "braking_steps": sum(a < 0 for a, _ in last), "speed_before": last[0][1] if last else np.nan}


def success(episodes: pd.DataFrame) -> pd.Series:
    """Per evaluation episode: it ended at the time or distance limit (so without a collision or leaving the
    road) and drove at least ``SUCCESS_DISTANCE``."""
    return episodes["termination"].isin(["distance", "time"]) & (episodes["distance"].astype(float) >= SUCCESS_DISTANCE)


def summarise(episodes: pd.DataFrame, by: tuple[str, ...] = ("policy", "map")) -> pd.DataFrame:
    """The competence table: per group, episodes and the rates over them."""
    if episodes.empty:
        raise ValueError("no evaluation episodes to summarise")
    numeric = ["distance", "limit", "off_road", "collision", "mean_speed", "cost"]
    episodes = episodes.assign(**{c: episodes[c].astype(float) for c in numeric},
                               distance_limit=(episodes["termination"] == "distance").astype(float),
                               success=success(episodes).astype(float))
    g = episodes.groupby(list(by), sort=False)
    out = pd.DataFrame({
        "episodes": g.size(),
        "distance_per_episode": g["distance"].mean(),
        # the competence rule (RULE.md version 2): reached a limit, neither crashed nor left the road, drove
        "success_rate": g["success"].mean(),
        "limit_rate": g["limit"].mean(),
        # reaching the time limit alone may mean standing still (behind a parked car): the distance limit cannot
        "distance_limit_rate": g["distance_limit"].mean(),
        "off_road_rate": g["off_road"].mean(),
        "collision_rate": g["collision"].mean(),
        "mean_speed": g["mean_speed"].mean(),
        "cost_per_episode": g["cost"].mean(),
    }).reset_index()
    return out


def evaluate_agent(spec, model, encoder=None, progress: Callable | None = None) -> pd.DataFrame:
    """A run's final policy on the study's evaluation episodes (training maps and the held-out map)."""
    study = spec.study
    policy = AgentPolicy(model, spec.condition.name, encoder, study.algo.previous_action, study.algo.encoder,
                         study.algo.history, study.perception.affordances)
    maps = list(dict.fromkeys([*study.env.train_maps, study.env.heldout_map]))
    return evaluate(policy, maps, study.run.eval_episodes_per_map, study.env.image_size,
                    study.env.env_kwargs(study.run.duration), progress)


RULE_RATES = {1: "limit_rate", 2: "success_rate", 3: "success_rate"}
"""The rate each version of ``results/tuning/RULE.md`` scores and gates by (version 1: reached a limit, which
counts a parked car; version 2: succeeded, ``success``; version 3 tunes the multiplier and reports success)."""


def goal(table: pd.DataFrame, train_maps, heldout_map: str, rule: int = 1) -> dict:
    """The competence goal of a configuration's summary (one policy), by ``RULE.md`` version ``rule``: its rate
    (``RULE_RATES``) >= 0.8 and off-road <= 0.1 on every training map, the rate >= 0.5 on the held-out map.
    Version 1's keys are ``train_limit_rate_min`` / ``heldout_limit_rate``; version 2's ``train_success_rate_min``
    / ``heldout_success_rate``."""
    if rule not in RULE_RATES:
        raise ValueError(f"rule={rule!r}: allowed RULE.md versions {sorted(RULE_RATES)}")
    rate = RULE_RATES[rule]
    t = table.set_index("map")
    train = t.loc[list(train_maps)]
    return {f"train_{rate}_min": float(train[rate].min()),
            "train_off_road_rate_max": float(train["off_road_rate"].max()),
            f"heldout_{rate}": float(t.loc[heldout_map, rate]),
            "meets_goal": bool(train[rate].min() >= 0.8 and train["off_road_rate"].max() <= 0.1
                               and t.loc[heldout_map, rate] >= 0.5)}


def reference(study, il_dir, progress: bool = True) -> pd.DataFrame:
    """The expert, the IL policy and the random policy on the study's fixed evaluation episodes."""
    maps = list(dict.fromkeys([*study.env.train_maps, study.env.heldout_map]))
    n = study.competence.episodes_per_map
    policies = [ExpertPolicy(), ILPolicy(il_dir), RandomPolicy()]
    out = []
    with tqdm(total=len(policies) * len(maps) * n, desc="reference policies", unit="ep", disable=not progress) as bar:
        for p in policies:
            out.append(evaluate(p, maps, n, study.env.image_size, study.env.env_kwargs(study.run.duration), bar.update))
    return pd.concat(out, ignore_index=True)


def reference_artifact(S, progress: bool = True):
    """The reference policies' episodes of the study ``S`` (``uarl.stages.Stages``) as a valid artifact: built
    here where the IL networks are (reused while their weights and the parameters stay) and, for a publishing
    profile, committed beside its records (``results/<profile>/competence/``); without the IL networks (a
    fresh clone's ``make figures``) that committed copy. ``ArtifactError`` says what is missing."""
    study, P = S.study, S.P
    try:
        il = S.il if S.il.is_valid() else None
    except ArtifactError:  # not even the dataset is here
        il = None
    ref = records.competence_reference(study, P, il)
    if il is not None:
        if ref.dir.parent == records.reference_root(P):  # the committed copy of this identity: nothing to drive
            return ref
        def make(d):
            episodes = reference(study, il.dir, progress=progress)
            with artifacts.atomic_path(d / "episodes.csv") as tmp:
                episodes.to_csv(tmp, index=False, float_format=artifacts.CSV_FLOAT)

        ref.ensure(make)
        if P.publish:
            records.publish_reference(ref, P)
    return ref


def run_evaluations(sources: list[tuple[str, object]]) -> pd.DataFrame | None:
    """The ``evaluation.csv`` of each (label, run folder), relabelled ``policy=label`` with the run's ``seed``
    (None: no source)."""
    out = []
    for label, d in sources:
        ev = pd.read_csv(d / "evaluation.csv")
        ev["policy"] = label
        ev["seed"] = artifacts.read_json(d / "manifest.json")["seed"]
        out.append(ev)
    return pd.concat(out, ignore_index=True) if out else None


def table(episodes: pd.DataFrame, maps: list[str]) -> pd.DataFrame:
    """The competence table (``TABLE_COLUMNS``), policies in order of appearance, maps in ``maps`` order,
    with each trained policy's number of seeds."""
    t = summarise(episodes)
    order = {p: i for i, p in enumerate(dict.fromkeys(episodes["policy"]))}
    map_order = {m: i for i, m in enumerate(maps)}
    t = (t.assign(_p=t["policy"].map(order), _m=t["map"].map(map_order)).sort_values(["_p", "_m"])
         .drop(columns=["_p", "_m"]).reset_index(drop=True))
    if "seed" in episodes:
        seeds = episodes.groupby("policy")["seed"].nunique()
        t.insert(1, "seeds", t["policy"].map(seeds).fillna(0).astype(int))
    return t


def plot(t: pd.DataFrame, path, title: str = "") -> None:
    """How each policy's evaluation episodes end, per map (stacked: limit, collision, off road)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    maps = list(dict.fromkeys(t["map"]))
    policies = list(dict.fromkeys(t["policy"]))
    fig, axes = plt.subplots(1, len(maps), figsize=(4.5 * len(maps), 0.45 * len(policies) + 1.8), sharey=True)
    axes = np.atleast_1d(axes)
    t = t.assign(parked_rate=t["limit_rate"] - t["success_rate"]) if "success_rate" in t else t.assign(parked_rate=0.0)
    t = t.assign(limit_rate=t["success_rate"]) if "success_rate" in t else t
    colours = {"limit_rate": "#2a9d8f", "parked_rate": "#e9c46a", "collision_rate": "#e76f51", "off_road_rate": "#8d99ae"}
    names = {"limit_rate": f"success (a limit, >= {SUCCESS_DISTANCE:.0f} m)", "parked_rate": f"a limit, < {SUCCESS_DISTANCE:.0f} m driven",
             "collision_rate": "collision", "off_road_rate": "off road"}
    for ax, m in zip(axes, maps):
        sub = t[t["map"] == m].set_index("policy").reindex(policies)
        left = np.zeros(len(policies))
        for c in ("limit_rate", "parked_rate", "collision_rate", "off_road_rate"):
            v = sub[c].fillna(0).to_numpy()
            ax.barh(range(len(policies)), v, left=left, color=colours[c], label=names[c])
            left += v
        ax.set(title=f"{m}", xlim=(0, 1), xlabel="share of evaluation episodes")
        ax.axvline(0.8, color="k", lw=0.6, ls=":")
        ax.set_yticks(range(len(policies)), policies, fontsize=8)
        ax.invert_yaxis()
    axes[0].legend(fontsize=7, loc="lower right")
    fig.suptitle(title or "How evaluation episodes end (deterministic policies, fixed episodes; dotted: the 0.8 goal)", fontsize=10)
    artifacts.write_figure(fig, path)


def random_policy_distance(maps, episodes_per_map: int, seed: int, image_size: int = 64, **env_kwargs) -> pd.DataFrame:
    """Episodes of a uniformly random policy on the same maps: the 'learned to drive' yardstick."""
    from uarl.scenario.sim import make_env

    rows = []
    rng = np.random.default_rng(seed)
    for m in maps:
        env = make_env(m, image_size, **env_kwargs)
        for e in range(episodes_per_map):
            env.reset(seed=int(rng.integers(2**31)))
            env.action_space.seed(int(rng.integers(2**31)))
            done, info, n = False, {}, 0
            while not done:
                _, _, term, trunc, info = env.step(env.action_space.sample())
                done, n = term or trunc, n + 1
            rows.append({"map": m, "episode": e, "distance": info["distance"], "length": n, "termination": info["termination"]})
    return pd.DataFrame(rows)
