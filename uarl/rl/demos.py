"""The expert's demonstrations, seen as the agent sees the road (``algo.demonstrations``), and their buffer.

An artifact (``demonstrations(spec)``, under ``build/<profile>/demonstrations/``): the IDM/MOBIL expert
(``uarl.scenario.expert``) drives the training maps, one environment per map, through the run's own vector
environment (``uarl.rl.train.make_vec_env``: the same encoder, affordance history, previous action and reward
wrapper as its RL steps), so that every observation is the one the agent would have had. A
``dart_fraction`` of the episodes executes the expert's command plus DART noise (Laskey et al. 2017: AR(1),
stationary sd ``dart_sd``, correlation ``dart_rho``), the rest the command itself; the label is always the
expert's own command. Episodes are collected until at least ``transitions`` transitions of finished
episodes are in (the episodes in flight then are dropped): whole episodes, in a fixed order.

Stored in Minari's format (``minari.MinariStorage``, its arrow backend; the Farama Foundation's standard for
offline datasets beside gymnasium) in the artifact's ``minari/`` folder, one Minari episode per episode:
``observations`` (T + 1 of them: the reset's, then each step's, the last one the terminal observation),
``actions`` (the executed ones), ``rewards`` (the run's reward), ``terminations`` apart from ``truncations``,
and ``infos`` (T + 1 rows, Minari's convention: row 0 the reset's, row t + 1 step t's) with
``command`` (the expert's command at observation t, in row t; NaN in the last row) and the reward's parts of
step t in row t + 1: ``r_task``, ``c_coll`` (v_impact^2 on a collision), ``speed`` (every constant penalty's
v^2), ``g`` and ``signal`` (the run condition's risk factor and raw signal; NaN without an estimator), so that
every condition's reward can be computed on the demonstrations as on its own steps (``Demonstrations.reward``).

Episode seeds come from ``demo_seed(seed, map, episode)``: 32-bit hashes above ``MIN_SEED`` (so never an
evaluation episode's seed, ``uarl.rl.competence.EVAL_SEED`` + e, nor a run's first reset, its seed + env
index), salted apart from the perception network's rollouts.
"""

from __future__ import annotations

import dataclasses
import math
import random
import time
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm import tqdm

from uarl import artifacts, encoders
from uarl import behaviour as B
from uarl.artifacts import Artifact, ArtifactError
from uarl.behaviour import identity
from uarl.plumbing import seed_everything
from uarl.rl.envs import make_vec_env

MINARI_DIR = "minari"
EPISODES = "episodes.csv"
SALT = 0xDE305
MIN_SEED = 10_000_000
"""Every demonstration episode's env seed is at least this (evaluation seeds are 900,000 + e)."""
INFO_PARTS = ("r_task", "c_coll", "speed", "g", "signal")
"""The reward's parts of each step (``uarl.rl.reward``), stored beside the command."""


def demo_seed(seed: int, map_index: int, episode: int) -> int:
    """The env seed of demonstration episode ``episode`` on training map ``map_index``."""
    k = 0
    while True:
        s = int(np.random.SeedSequence([int(seed), SALT, int(map_index), int(episode), k]).generate_state(1)[0])
        if s >= MIN_SEED:
            return s
        k += 1


def noisy(episode: int, fraction: float) -> bool:
    """Whether episode ``episode`` executes DART noise: exactly ``fraction`` of every run of episodes, spread evenly
    (episode e is noisy when floor((e + 1) f) > floor(e f))."""
    return math.floor((episode + 1) * fraction + 1e-9) > math.floor(episode * fraction + 1e-9)


def params(spec) -> dict:
    """What determines the demonstrations of a run's study and condition: the data options, the scenario, the
    observation (encoder, history, previous action, affordance set) and the reward (coefficients, estimator)."""
    s, c = spec.study, spec.condition
    a = s.algo
    return {"data": identity(a.demonstrations.data), "env": identity(s.env), "duration": s.run.duration,
            "encoder": a.encoder, "history": a.history, "previous_action": a.previous_action,
            "affordances": s.perception.affordances, "reward": identity(s.reward), "l_risk": c.l_risk,
            "risk": identity(c.risk) if c.risk is not None else None,
            "risk_every": s.run.risk_every, "risk_schedule": s.run.risk_schedule,
            **({"encoder_options": identity(a, exclude=set(type(a).model_fields) - set(encoders.get(a.encoder).options))}
               if encoders.get(a.encoder).options else {})}


def artifact(spec) -> Artifact:
    """The demonstrations' artifact for a run (its inputs: the artifacts its observation and reward read)."""
    run = spec.artifact
    comps = ["scenario", "expert", "demonstrations.rl", "reward"]
    comps += [k for k in run.behaviour if k.startswith(("affordances", "encoder.", "estimator.", "il_network",
                                                         "mc_dropout", "calibration", "perception"))]
    return Artifact(root=Path(run.root).parent / "demonstrations", name=f"demos_{spec.study.algo.encoder}", kind="demonstrations",
                    params=params(spec), inputs=dict(run.inputs), behaviour=B.versions(tuple(sorted(set(comps)))),
                    seed=spec.study.algo.demonstrations.data.seed, profile=run.profile, require_clean=run.require_clean,
                    made_by="the first run that learns from them (uarl.rl.train.run)")


def collection_spec(spec):
    """The run's spec with one environment per training map and fresh episode seeds (the demonstrations')."""
    s = spec.study
    run = s.run.model_copy(update={"n_envs": len(s.env.train_maps), "common_random_numbers": False})
    return dataclasses.replace(spec, study=s.model_copy(update={"run": run}))


class _Seeds:
    """Resets the k-th episode of environment i with ``demo_seed(seed, i, k)``."""

    def __init__(self, seed: int) -> None:
        self.seed = int(seed)

    def __call__(self, env, i: int):
        import gymnasium as gym

        base_seed = self.seed

        class DemoSeeds(gym.Wrapper):
            def __init__(self, e) -> None:
                super().__init__(e)
                self.k, self.current = 0, None

            def reset(self, *, seed=None, options=None):  # the caller's seed is ignored: the demonstrations' own
                self.current = demo_seed(base_seed, i, self.k)
                self.k += 1
                obs, info = self.env.reset(seed=self.current, options=options)
                info["episode_seed"] = self.current
                return obs, info

        return DemoSeeds(env)


def collect(spec, encoder=None, progress: bool = True) -> tuple[list, object, object]:
    """The demonstrations as Minari episode buffers (``minari.data_collector.EpisodeBuffer``) with their summary
    rows, and the observation and action spaces they were seen in."""
    from minari.data_collector import EpisodeBuffer

    from uarl.scenario.expert import IDMExpert

    d = spec.study.algo.demonstrations.data
    cs = collection_spec(spec)
    venv = make_vec_env(cs, encoder, wrap=_Seeds(d.seed))
    base = venv.unwrapped
    n = venv.num_envs
    expert = IDMExpert()
    episode = [0] * n
    obs = venv.reset()
    seeds = [base.envs[i].current for i in range(n)]
    rngs = [np.random.default_rng([s, 1]) for s in seeds]
    noise = [np.zeros(2) for _ in range(n)]
    bufs = [_open(obs, i) for i in range(n)]
    done_eps, total = [], 0
    bar = tqdm(total=d.transitions, desc="expert demonstrations", unit="tr", disable=not progress)
    while total < d.transitions:
        commands = np.stack([expert(base.envs[i]) for i in range(n)]).astype(np.float32)
        executed = commands.copy()
        for i in range(n):
            if noisy(episode[i], d.dart_fraction) and d.dart_sd > 0:
                noise[i] = d.dart_rho * noise[i] + math.sqrt(1 - d.dart_rho ** 2) * d.dart_sd * rngs[i].standard_normal(2)
                executed[i] = np.clip(commands[i] + noise[i], -1.0, 1.0)
        obs, rewards, dones, infos = venv.step(executed)
        for i in range(n):
            b = bufs[i]
            b["command"].append(commands[i])
            b["actions"].append(executed[i])
            b["rewards"].append(float(rewards[i]))
            for k in INFO_PARTS:
                b[k].append(float(infos[i][k]))
            if not dones[i]:
                _append_obs(b, {k: v[i] for k, v in obs.items()})
            else:
                truncated = bool(infos[i].get("TimeLimit.truncated", False))
                _append_obs(b, infos[i]["terminal_observation"])
                T = len(b["actions"])
                done_eps.append((EpisodeBuffer(
                    id=len(done_eps), seed=int(seeds[i]), observations={k: np.stack(v) for k, v in b["obs"].items()},
                    actions=np.stack(b["actions"]), rewards=np.asarray(b["rewards"], np.float64),
                    terminations=np.full(T, False) | np.r_[np.zeros(T - 1, bool), [not truncated]],
                    truncations=np.r_[np.zeros(T - 1, bool), [truncated]],
                    infos={"command": np.concatenate([np.stack(b["command"]), np.full((1, 2), np.nan, np.float32)]),
                           # scalars as lists: minari 0.5.4's arrow storage cannot read back a 1-D array's shape
                           **{k: [math.nan, *b[k]] for k in INFO_PARTS}}),
                    {"map": cs.env_maps[i], "episode": episode[i], "env_seed": int(seeds[i]), "steps": T,
                     "dart": noisy(episode[i], d.dart_fraction), "termination": infos[i].get("termination", ""),
                     "distance": float(infos[i].get("distance", np.nan)), "return": float(np.sum(b["rewards"]))}))
                total += T
                bar.update(T)
                episode[i] += 1
                seeds[i] = base.envs[i].current
                rngs[i] = np.random.default_rng([seeds[i], 1])
                noise[i] = np.zeros(2)
                bufs[i] = _open(obs, i)
    bar.close()
    spaces = (venv.observation_space, venv.action_space)
    venv.close()
    return done_eps, *spaces


def _open(obs, i: int) -> dict:
    b = {"obs": {k: [] for k in obs}, "actions": [], "rewards": [], "command": [], **{k: [] for k in INFO_PARTS}}
    _append_obs(b, {k: v[i] for k, v in obs.items()})
    return b


def _append_obs(b: dict, o: dict) -> None:
    for k in b["obs"]:
        b["obs"][k].append(np.asarray(o[k], np.float32).copy())


def build(spec, d: Path, encoder=None, progress: bool = True) -> None:
    """Collect the demonstrations and write them (Minari's arrow format) and their episode table into ``d``."""
    from minari.dataset.minari_storage import MinariStorage

    eps, observation_space, action_space = collect(spec, encoder, progress)
    storage = MinariStorage.new(d / MINARI_DIR, observation_space=observation_space, action_space=action_space,
                                data_format="arrow")
    storage.update_metadata({"dataset_id": f"uarl/town/{spec.study.algo.encoder}-expert-v0",
                             "algorithm_name": "IDM/MOBIL expert (uarl.scenario.expert), DART noise on a share",
                             "minari_version": _minari_version(), "author": {"uarl"}})
    storage.update_episodes([e for e, _ in eps])
    with artifacts.atomic_path(d / EPISODES) as tmp:
        pd.DataFrame([row for _, row in eps]).to_csv(tmp, index=False, float_format=artifacts.CSV_FLOAT)


def _minari_version() -> str:
    import minari

    return minari.__version__


def demonstrations(spec, encoder=None, progress: bool = True) -> Artifact:
    """The run's demonstrations, built if they are not there (reused if valid, like every artifact)."""
    art = artifact(spec)
    waited = 0.0
    while not art.is_valid():
        try:
            with _own_streams(spec.study.algo.demonstrations.data.seed):  # the run's streams as if they had been reused
                art.ensure(lambda d: build(spec, d, encoder, progress))
        except ArtifactError as e:  # another run of the same observation is collecting them: wait for it
            if "being written by another process" not in str(e) or waited > WAIT_S:
                raise
            time.sleep(5.0)
            waited += 5.0
    return art


WAIT_S = 3600.0
"""How long a run waits for another process that collects the same demonstrations."""


class _own_streams:
    """Every global random stream seeded by the demonstrations' seed inside, and put back as it was after."""

    def __init__(self, seed: int) -> None:
        self.seed = int(seed)

    def __enter__(self):
        import torch

        self.saved = (np.random.get_state(), random.getstate(), torch.get_rng_state())
        seed_everything(self.seed)

    def __exit__(self, *exc):
        import torch

        np.random.set_state(self.saved[0])
        random.setstate(self.saved[1])
        torch.set_rng_state(self.saved[2])
        return False


@dataclasses.dataclass
class Demonstrations:
    """The demonstrations as flat arrays, one row per transition: ``obs`` / ``next_obs`` (dicts of arrays),
    ``actions`` (executed), ``commands`` (the labels), ``terminations`` (no bootstrap), the reward's parts."""

    obs: dict
    next_obs: dict
    actions: np.ndarray
    commands: np.ndarray
    terminations: np.ndarray
    parts: dict

    def __len__(self) -> int:
        return len(self.actions)

    def reward(self, coefficients) -> np.ndarray:
        """The reward of every transition under ``coefficients`` (``uarl.rl.reward.RewardCoefficients``), as
        ``uarl.rl.reward.reward_terms`` computes it on the agent's own steps."""
        k = coefficients
        r = k.l_task * self.parts["r_task"] - k.l_coll * self.parts["c_coll"]
        if k.l_risk > 0:
            g = self.parts["g"]
            if not np.all(np.isfinite(g)):
                raise ValueError("these demonstrations carry no risk factor g (collected without this condition's "
                                 "estimator): l_risk > 0 cannot be computed on them")
            r = r - k.l_risk * self.parts["speed"] ** 2 * g
        return r.astype(np.float32)


def load(d: Path) -> Demonstrations:
    """The demonstrations of an artifact folder, read back through Minari."""
    from minari import MinariDataset

    ds = MinariDataset(Path(d) / MINARI_DIR)
    obs, nxt, acts, cmds, term, parts = {}, {}, [], [], [], {k: [] for k in INFO_PARTS}
    for ep in ds.iterate_episodes():
        for k, v in ep.observations.items():
            obs.setdefault(k, []).append(np.asarray(v[:-1]))
            nxt.setdefault(k, []).append(np.asarray(v[1:]))
        acts.append(np.asarray(ep.actions))
        cmds.append(np.asarray(ep.infos["command"][:-1]))
        term.append(np.asarray(ep.terminations))
        for k in INFO_PARTS:
            parts[k].append(np.asarray(ep.infos[k][1:], np.float64))
    cat = np.concatenate
    return Demonstrations({k: cat(v).astype(np.float32) for k, v in obs.items()},
                          {k: cat(v).astype(np.float32) for k, v in nxt.items()}, cat(acts).astype(np.float32),
                          cat(cmds).astype(np.float32), cat(term).astype(bool), {k: cat(v) for k, v in parts.items()})
