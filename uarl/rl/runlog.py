"""What a run logs while it trains: episodes, collisions, every step, recorded episodes and diagnostics.

``RunLogger`` collects them from the training loop's callback (``uarl.rl.train.run``) and flushes them at every
checkpoint and at the end; ``replay_diagnostics`` reads the critic and actor on a replay batch with a generator
of its own (the training's random streams never see it). The files are described in ``uarl.rl.train``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pandas as pd

from uarl import artifacts
from uarl.pipeline import RunSpec
from uarl.rl import algos
from uarl.rl.logs import COLLISIONS, DIAGNOSTICS, EPISODES, STEP_COLUMNS, STEPS, write_steps


def write_csv(df: pd.DataFrame, path: Path) -> None:
    with artifacts.atomic_path(path) as tmp:
        df.to_csv(tmp, index=False, float_format="%.6g")


class RunLogger:
    """Collects episodes, collisions and recorded episodes; flushes them at checkpoints."""

    EPISODE_COLUMNS = ["condition", "seed", "episode", "env", "map", "end_step", "return", "length", "distance",
                       "termination", "collision", "impact_speed", "hit", "mean_speed", "mean_g", "mean_signal",
                       "r_task", "c_coll", "c_risk"]
    COLLISION_COLUMNS = ["condition", "seed", "step", "episode", "env", "map", "speed", "hit"]
    FRAME_KEYS = ("g", "signal", "speed", "throttle", "steering", "lateral_offset", "distance", "gap", "ttc")

    def __init__(self, spec: RunSpec, run_dir: Path, episodes: list[dict], collisions: list[dict], next_episode: int, recorded: int):
        self.spec, self.dir = spec, run_dir
        self.condition = spec.condition.name
        self.episodes, self.collisions = episodes, collisions
        self.next_episode, self.recorded = next_episode, recorded
        self.acc = [self._blank() for _ in range(spec.study.run.n_envs)]
        self.frames: list[dict] = []
        self.diagnostics: list[dict] = []
        self.steps: dict[str, list] = {c: [] for c in STEP_COLUMNS}
        """Rows of finished episodes (an episode's rows join when it ends: none of one in flight at a checkpoint)."""
        self._open: list[list[tuple]] = [[] for _ in range(spec.study.run.n_envs)]
        self._window = {"n": 0, "throttle": 0.0, "brake": 0, "steer_abs": 0.0, "saturated": 0}

    @staticmethod
    def _blank() -> dict:
        return {"return": 0.0, "length": 0, "speed": 0.0, "g": [], "signal": [], "r_task": 0.0, "c_coll": 0.0, "c_risk": 0.0}

    def step(self, step: int, actions: np.ndarray, new_obs: dict, dones: np.ndarray, infos: list[dict]) -> None:
        run = self.spec.study.run
        w, a_ = self._window, np.asarray(actions, dtype=np.float64)
        w["n"] += len(a_)
        w["throttle"] += float(a_[:, 0].sum())
        w["brake"] += int((a_[:, 0] < 0).sum())
        w["steer_abs"] += float(np.abs(a_[:, 1]).sum())
        w["saturated"] += int((np.abs(a_) > 0.95).any(axis=1).sum())
        for i, (done, info) in enumerate(zip(dones, infos)):
            a = self.acc[i]
            a["return"] += info["reward"]
            a["length"] += 1
            a["speed"] += info["speed"]
            a["r_task"] += info["r_task"]
            a["c_coll"] += info["c_coll"]
            a["c_risk"] += info["c_risk"]
            if np.isfinite(info["g"]):
                a["g"].append(info["g"])
                a["signal"].append(info["signal"])
            self._open[i].append((step, i, a["length"] - 1, info["speed"], float(actions[i][0]), float(actions[i][1]), info["g"],
                                  info["signal"], info["r_task"], info["c_coll"], info["c_risk"], info["reward"],
                                  info.get("gap", np.nan), info.get("ttc", np.nan), info["lateral_offset"], info["distance"],
                                  info["crashed"], info["off_road"], info["termination"] if done else ""))
            if i == 0:
                if "camera" in info:  # encoder il_features: the observation holds features, the image is here
                    image = info["camera"]
                else:
                    image = info["terminal_observation"]["image"] if done and "terminal_observation" in info else new_obs["image"][0]
                self.frames.append({"image": image, "throttle": float(actions[0][0]), "steering": float(actions[0][1]),
                                    **{k: info[k] for k in self.FRAME_KEYS if k in info},
                                    # the aligned risk schedule's clock, so that readers know the scored frames
                                    **({"vector_step": step // run.n_envs} if run.risk_schedule == "aligned" else {})})
            if not done:
                continue
            ep = self.next_episode
            self.next_episode += 1
            self._close_episode(i, ep)
            collided = info["termination"] == "collision"
            self.episodes.append({
                "condition": self.condition, "seed": self.spec.seed, "episode": ep, "env": i, "map": info["map"], "end_step": step,
                "return": a["return"], "length": a["length"], "distance": info["distance"], "termination": info["termination"],
                "collision": collided, "impact_speed": info["impact_speed"] if collided else np.nan, "hit": info["hit"],
                "mean_speed": a["speed"] / a["length"], "mean_g": float(np.mean(a["g"])) if a["g"] else np.nan,
                "mean_signal": float(np.mean(a["signal"])) if a["signal"] else np.nan,
                "r_task": a["r_task"], "c_coll": a["c_coll"], "c_risk": a["c_risk"],
                **({"episode_seed": info["episode_seed"]} if "episode_seed" in info else {}),
                **({"lagrange_multiplier": info["lagrange_multiplier"]} if "lagrange_multiplier" in info else {}),
            })
            if collided:
                self.collisions.append({"condition": self.condition, "seed": self.spec.seed, "step": step, "episode": ep, "env": i,
                                        "map": info["map"], "speed": info["impact_speed"], "hit": info["hit"]})
            if i == 0:
                hit_obstacle = collided and info["hit"] == "obstacle"
                if self.recorded < run.max_recorded and (hit_obstacle or ep % run.record_every == 0):
                    self._save_recording(ep, info)
                self.frames = []
            self.acc[i] = self._blank()

    _OPEN_ORDER = ("step", "env", "t", "speed", "throttle", "steering", "g", "signal", "r_task", "c_coll", "c_risk", "reward",
                   "gap", "ttc", "lateral_offset", "distance", "crashed", "off_road", "termination")

    def _close_episode(self, i: int, episode: int) -> None:
        rows = self._open[i]
        for name, col in zip(self._OPEN_ORDER, zip(*rows)):
            self.steps[name].extend(col)
        self.steps["episode"].extend([episode] * len(rows))
        self._open[i] = []

    def steps_table(self):
        """The step log as a pyarrow table (typed, rounded columns)."""
        import pyarrow as pa

        arrays = {}
        for name, (dtype, decimals) in STEP_COLUMNS.items():
            values = self.steps[name]
            if dtype == "str":
                arrays[name] = pa.array(values, type=pa.string()).dictionary_encode()
                continue
            v = np.asarray(values, dtype=np.float64 if dtype == "float32" else dtype)
            if decimals is not None:
                v = np.round(v, decimals)
            arrays[name] = pa.array(v.astype(dtype))
        return pa.table(arrays)

    def _save_recording(self, episode: int, info: dict) -> None:
        f = self.frames
        artifacts.save_npz(
            self.dir / "recorded" / f"ep_{episode:05d}.npz",
            images=np.stack([x["image"] for x in f]).astype(np.uint8),
            **{k: np.array([x.get(k, np.nan) for x in f], dtype=np.float32) for k in self.FRAME_KEYS},
            **({"vector_step": np.array([x["vector_step"] for x in f], dtype=np.int64)} if "vector_step" in f[0] else {}),
            meta=np.array(json.dumps({"episode": episode, "map": info["map"], "termination": info["termination"], "hit": info["hit"],
                                      "condition": self.condition, "seed": self.spec.seed})),
        )
        self.recorded += 1

    def diagnose(self, step: int, model) -> None:
        """One row of ``diagnostics.csv``: the executed actions since the last row, and the
        critic's Q and the actor's pre-tanh outputs on a replay batch (drawn with its own RNG,
        so the diagnostics never change the training's random stream)."""
        w = self._window
        row = {"step": step, "updates": int(getattr(model, "_n_updates", 0)),
               "exec_throttle_mean": w["throttle"] / max(w["n"], 1), "exec_brake_frac": w["brake"] / max(w["n"], 1),
               "exec_steer_abs_mean": w["steer_abs"] / max(w["n"], 1), "exec_saturated_frac": w["saturated"] / max(w["n"], 1)}
        row.update(replay_diagnostics(model, np.random.default_rng([self.spec.seed, step, 0xD1A6]), algos.get(self.spec.algo)))
        self.diagnostics.append(row)
        self._window = {"n": 0, "throttle": 0.0, "brake": 0, "steer_abs": 0.0, "saturated": 0}

    def flush(self) -> None:
        write_steps(self.steps_table(), self.dir / STEPS)
        write_csv(pd.DataFrame(self.diagnostics), self.dir / DIAGNOSTICS)
        columns = (self.EPISODE_COLUMNS + (["episode_seed"] if self.spec.study.run.common_random_numbers else [])
                   + (["lagrange_multiplier"] if self.spec.study.algo.lagrangian is not None else []))
        write_csv(pd.DataFrame(self.episodes, columns=columns), self.dir / EPISODES)
        write_csv(pd.DataFrame(self.collisions, columns=self.COLLISION_COLUMNS), self.dir / COLLISIONS)

    def progress(self, step: int, total: int) -> dict:
        return {"steps": step, "total": total, "episodes": len(self.episodes), "collisions": len(self.collisions), "pid": os.getpid()}


DIAGNOSTIC_BATCH = 256


def replay_diagnostics(model, rng: np.random.Generator, algo: "algos.Algorithm | None" = None) -> dict:
    """Critic Q (mean, sd) and actor statistics on a batch of replay states (NaN while it is too small)."""
    import torch

    algo = algo or algos.get()
    buf = model.replay_buffer
    n_pos = buf.buffer_size if buf.full else buf.pos
    keys = ("q_mean", "q_sd", "actor_pre_tanh_abs_throttle", "actor_pre_tanh_abs_steer", "actor_saturated_frac",
            "actor_throttle_mean", "actor_steer_abs_mean")
    n = min(DIAGNOSTIC_BATCH, n_pos * buf.n_envs)
    if n < 16:
        return dict.fromkeys(keys, np.nan)
    pos = rng.integers(n_pos, size=n)
    env = rng.integers(buf.n_envs, size=n)
    dev = model.device
    obs = {k: torch.as_tensor(v[pos, env]).to(dev) for k, v in buf.observations.items()}
    actions = torch.as_tensor(buf.actions[pos, env]).to(dev)
    with torch.no_grad():
        q = model.critic(obs, actions)[0][:, 0]
        pre = algo.pre_tanh(model, obs)
        act = torch.tanh(pre)
    pre_abs = pre.abs().mean(0).cpu().numpy()
    return {"q_mean": float(q.mean()), "q_sd": float(q.std()), "actor_pre_tanh_abs_throttle": float(pre_abs[0]),
            "actor_pre_tanh_abs_steer": float(pre_abs[1]), "actor_saturated_frac": float((act.abs() > 0.95).any(1).float().mean()),
            "actor_throttle_mean": float(act[:, 0].mean()), "actor_steer_abs_mean": float(act[:, 1].abs().mean())}
