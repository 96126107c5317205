"""DDPG runs of both conditions (paper §III-B, Algorithm 2), with logs and resumable checkpoints.

DDPG is stable-baselines3's (``MultiInputPolicy``: a CNN on the camera image, the speed
concatenated): state = (image, speed), action = (throttle/brake, steering), Gaussian
exploration noise, replay buffer, target networks with soft updates (tau).

A *run* is one (condition, seed): ``baseline`` (l_risk = 0) or ``uncertainty_aware``
(l_risk > 0, the IL network's MC-dropout variance in the reward). Both conditions of a
study come from one ``RLConfig`` and differ only in ``condition``.

Files of a run, under ``build/<profile>/rl/<condition>_seed<k>/``:

* ``episodes.csv``   every training episode: return, length, distance, termination, mean
                     speed, mean Var, ...;
* ``collisions.csv`` every collision during training: step, episode, speed at impact (m/s),
                     what was hit;
* ``recorded/ep_XXXXX.npz`` per-step frames, Var, speed and action of some episodes of
                     environment 0 (every ``record_every``-th, and those ending in a
                     collision with a parked car, up to ``max_recorded``);
* ``checkpoint/``    model, replay buffer and ``state.json``, every ``checkpoint_every``
                     steps. Logs are flushed together with each checkpoint, so a run
                     killed and started again resumes from its last checkpoint and neither
                     loses nor duplicates a logged episode or collision (episodes still in
                     flight at the checkpoint were never logged; they are abandoned);
* ``progress.json``  steps, episodes and collisions so far (read by the progress bars);
* ``run.json``       the manifest, written when the run completes.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import shutil
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from uarl import artifacts
from uarl.model import check_dropout
from uarl.reward import RewardCoefficients
from uarl.sim import check_image_size, check_map

CONDITIONS = ("baseline", "uncertainty_aware")
EPISODES, COLLISIONS, STATE, PROGRESS, RUN_MANIFEST = "episodes.csv", "collisions.csv", "state.json", "progress.json", "run.json"


def check_condition(condition: str) -> str:
    if condition not in CONDITIONS:
        raise ValueError(f"condition={condition!r}: allowed {list(CONDITIONS)}")
    return condition


@dataclass
class RLConfig:
    """One DDPG run. Everything but ``condition`` and ``seed`` is shared by a study.

    The DDPG defaults are the result of tuning on the baseline (see the README): with
    stable-baselines3's DDPG defaults (lr 1e-3, gamma 0.99, 100 random steps) and with
    lr 3e-4 / gamma 0.9 the actor saturated (full lock, full throttle) and every episode
    left the road within ~2 s; lr 1e-4, gamma 0.98, batch 128, 3,000 random steps before
    learning and noise 0.15 gave a policy that drives (mean 114 m per episode in the last
    tenth of an 8,000-step run, against 20 m at random).
    """

    condition: str = "baseline"
    seed: int = 0
    total_steps: int = 15_000
    """Environment transitions, all parallel environments together."""
    maps: tuple[str, ...] = ("track", "oval")
    """Environment i drives ``maps[i % len(maps)]``."""
    n_envs: int = 2
    image_size: int = 64
    duration: float = 40.0
    max_distance: float = 300.0
    other_vehicles: int = 4
    obstacles: int = 3
    waypoint_tolerance: float = 2.5
    """A waypoint counts when passed within this distance of the lane centre (m)."""
    l_task: float = 1.0
    l_coll: float = 0.1
    l_risk: float = 0.02
    """Risk coefficient of the uncertainty-aware condition (the baseline uses 0)."""
    mc_p: float = 0.3
    mc_N: int = 20
    il_checkpoint: str = ""
    """The IL network (``build/<profile>/imitation/best.pt``); needed by uncertainty_aware."""
    gamma: float = 0.98
    tau: float = 0.005
    learning_rate: float = 1e-4
    buffer_size: int = 20_000
    learning_starts: int = 3_000
    batch_size: int = 128
    gradient_steps: int = 1
    """Gradient steps after each step of the n parallel environments."""
    action_noise: float = 0.15
    net_arch: tuple[int, ...] = (64, 64)
    cnn_features: int = 64
    share_features_extractor: bool = False
    """One CNN for actor and critic (trained by both losses) instead of one each."""
    checkpoint_every: int = 2_000
    record_every: int = 25
    max_recorded: int = 40
    device: str = "auto"

    def __post_init__(self) -> None:
        check_condition(self.condition)
        self.maps = tuple(self.maps)
        self.net_arch = tuple(int(x) for x in self.net_arch)
        for m in self.maps:
            check_map(m, "maps")
        check_image_size(self.image_size)
        self.coefficients()  # validates l_task, l_coll, l_risk
        check_dropout(self.mc_p, "mc_p")
        if int(self.mc_N) < 2:
            raise ValueError(f"mc_N={self.mc_N}: an unbiased variance needs at least 2 MC samples")
        for name in ("total_steps", "n_envs", "buffer_size", "batch_size", "gradient_steps", "checkpoint_every", "record_every"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name}={getattr(self, name)}: must be a positive integer")
        if self.learning_starts < 0 or self.max_recorded < 0:
            raise ValueError("learning_starts and max_recorded must be >= 0")
        if not (0 < self.gamma <= 1 and 0 < self.tau <= 1 and self.learning_rate > 0 and self.action_noise >= 0):
            raise ValueError(f"gamma={self.gamma}, tau={self.tau} in (0, 1]; learning_rate={self.learning_rate} > 0; action_noise >= 0")
        if self.condition == "uncertainty_aware" and self.l_risk <= 0:
            raise ValueError(f"l_risk={self.l_risk}: the uncertainty_aware condition needs l_risk > 0")

    def coefficients(self) -> RewardCoefficients:
        k = RewardCoefficients(self.l_task, self.l_coll, self.l_risk)  # validates all three
        return k if self.condition == "uncertainty_aware" else replace(k, l_risk=0.0)

    @property
    def name(self) -> str:
        return f"{self.condition}_seed{self.seed}"

    def identity(self) -> dict:
        d = asdict(self)
        d.pop("device")
        d["maps"], d["net_arch"] = list(self.maps), list(self.net_arch)
        return d

    def env_kwargs(self) -> dict:
        return {"duration": self.duration, "max_distance": self.max_distance, "other_vehicles": self.other_vehicles,
                "obstacles": self.obstacles, "waypoint_tolerance": self.waypoint_tolerance}


def study(base: RLConfig, seeds: list[int], conditions: list[str] = list(CONDITIONS)) -> list[RLConfig]:
    """Runs of a study: every condition x seed, identical in everything else."""
    for c in conditions:
        check_condition(c)
    if not seeds:
        raise ValueError("seeds: give at least one seed")
    return [replace(base, condition=c, seed=int(s)) for c in conditions for s in seeds]


def check_il_checkpoint(cfg: RLConfig) -> None:
    """Fail before training if the uncertainty-aware run's IL network is missing or does not fit."""
    if cfg.condition != "uncertainty_aware":
        return
    from uarl.imitation import load_checkpoint

    if not cfg.il_checkpoint:
        raise ValueError("il_checkpoint: the uncertainty_aware condition needs the IL checkpoint (02_imitation's best.pt)")
    load_checkpoint(cfg.il_checkpoint, image_size=cfg.image_size, in_channels=3)


# --------------------------------------------------------------------------------------
# One run
# --------------------------------------------------------------------------------------
def make_vec_env(cfg: RLConfig):
    from stable_baselines3.common.vec_env import DummyVecEnv

    from uarl.reward import RiskAwareVecReward, VarianceEstimator
    from uarl.sim import make_env

    def factory(i: int):
        return lambda: make_env(cfg.maps[i % len(cfg.maps)], cfg.image_size, **cfg.env_kwargs())

    venv = DummyVecEnv([factory(i) for i in range(cfg.n_envs)])
    estimator = None
    if cfg.condition == "uncertainty_aware":
        from uarl.imitation import load_checkpoint
        from uarl.model import device
        from uarl.uncertainty import MCConfig

        model, _ = load_checkpoint(cfg.il_checkpoint, device=device(cfg.device), image_size=cfg.image_size, in_channels=3)
        estimator = VarianceEstimator(model, MCConfig(cfg.mc_p, int(cfg.mc_N)))
    return RiskAwareVecReward(venv, cfg.coefficients(), estimator)


def _new_model(cfg: RLConfig, venv):
    from stable_baselines3 import DDPG
    from stable_baselines3.common.noise import NormalActionNoise

    from uarl.model import device

    n_actions = venv.action_space.shape[0]
    return DDPG(
        "MultiInputPolicy",
        venv,
        learning_rate=cfg.learning_rate,
        buffer_size=cfg.buffer_size,
        learning_starts=cfg.learning_starts,
        batch_size=cfg.batch_size,
        tau=cfg.tau,
        gamma=cfg.gamma,
        train_freq=1,
        gradient_steps=cfg.gradient_steps,
        action_noise=NormalActionNoise(np.zeros(n_actions), cfg.action_noise * np.ones(n_actions)),
        policy_kwargs={"net_arch": list(cfg.net_arch), "features_extractor_kwargs": {"cnn_output_dim": cfg.cnn_features},
                       "share_features_extractor": cfg.share_features_extractor},
        seed=cfg.seed,
        device=device(cfg.device),
        verbose=0,
    )


def _write_csv(df: pd.DataFrame, path: Path) -> None:
    with artifacts.atomic_path(path) as tmp:
        df.to_csv(tmp, index=False, float_format="%.6g")


class RunLogger:
    """Collects episodes, collisions and recorded episodes; flushes them at checkpoints."""

    EPISODE_COLUMNS = ["condition", "seed", "episode", "env", "map", "end_step", "return", "length", "distance",
                       "termination", "collision", "impact_speed", "hit", "mean_speed", "mean_variance", "r_task", "c_coll", "c_risk"]
    COLLISION_COLUMNS = ["condition", "seed", "step", "episode", "env", "map", "speed", "hit"]

    def __init__(self, cfg: RLConfig, run_dir: Path, episodes: list[dict], collisions: list[dict], next_episode: int, recorded: int):
        self.cfg, self.dir = cfg, run_dir
        self.episodes, self.collisions = episodes, collisions
        self.next_episode, self.recorded = next_episode, recorded
        self.acc = [self._blank() for _ in range(cfg.n_envs)]
        self.frames: list[dict] = []

    @staticmethod
    def _blank() -> dict:
        return {"return": 0.0, "length": 0, "speed": 0.0, "var": [], "r_task": 0.0, "c_coll": 0.0, "c_risk": 0.0}

    def step(self, step: int, actions: np.ndarray, new_obs: dict, dones: np.ndarray, infos: list[dict]) -> None:
        cfg = self.cfg
        for i, (done, info) in enumerate(zip(dones, infos)):
            a = self.acc[i]
            a["return"] += info["reward"]
            a["length"] += 1
            a["speed"] += info["speed"]
            a["r_task"] += info["r_task"]
            a["c_coll"] += info["c_coll"]
            a["c_risk"] += info["c_risk"]
            if np.isfinite(info["variance"]):
                a["var"].append(info["variance"])
            if i == 0:
                image = info["terminal_observation"]["image"] if done and "terminal_observation" in info else new_obs["image"][0]
                self.frames.append({"image": image, "variance": info["variance"], "speed": info["speed"],
                                    "throttle": float(actions[0][0]), "steering": float(actions[0][1]),
                                    "lateral_offset": info["lateral_offset"], "distance": info["distance"]})
            if not done:
                continue
            ep = self.next_episode
            self.next_episode += 1
            collided = info["termination"] == "collision"
            self.episodes.append({
                "condition": cfg.condition, "seed": cfg.seed, "episode": ep, "env": i, "map": info["map"], "end_step": step,
                "return": a["return"], "length": a["length"], "distance": info["distance"], "termination": info["termination"],
                "collision": collided, "impact_speed": info["impact_speed"] if collided else np.nan, "hit": info["hit"],
                "mean_speed": a["speed"] / a["length"], "mean_variance": float(np.mean(a["var"])) if a["var"] else np.nan,
                "r_task": a["r_task"], "c_coll": a["c_coll"], "c_risk": a["c_risk"],
            })
            if collided:
                self.collisions.append({"condition": cfg.condition, "seed": cfg.seed, "step": step, "episode": ep, "env": i,
                                        "map": info["map"], "speed": info["impact_speed"], "hit": info["hit"]})
            if i == 0:
                hit_obstacle = collided and info["hit"] == "obstacle"
                if self.recorded < cfg.max_recorded and (hit_obstacle or ep % cfg.record_every == 0):
                    self._save_recording(ep, info)
                self.frames = []
            self.acc[i] = self._blank()

    def _save_recording(self, episode: int, info: dict) -> None:
        f = self.frames
        artifacts.save_npz(
            self.dir / "recorded" / f"ep_{episode:05d}.npz",
            images=np.stack([x["image"] for x in f]).astype(np.uint8),
            **{k: np.array([x[k] for x in f], dtype=np.float32) for k in ("variance", "speed", "throttle", "steering", "lateral_offset", "distance")},
            meta=np.array(json.dumps({"episode": episode, "map": info["map"], "termination": info["termination"], "hit": info["hit"],
                                      "condition": self.cfg.condition, "seed": self.cfg.seed})),
        )
        self.recorded += 1

    def flush(self) -> None:
        _write_csv(pd.DataFrame(self.episodes, columns=self.EPISODE_COLUMNS), self.dir / EPISODES)
        _write_csv(pd.DataFrame(self.collisions, columns=self.COLLISION_COLUMNS), self.dir / COLLISIONS)

    def progress(self, step: int, total: int) -> dict:
        return {"steps": step, "total": total, "episodes": len(self.episodes), "collisions": len(self.collisions)}


def _load_state(run_dir: Path, cfg: RLConfig) -> dict | None:
    path = run_dir / "checkpoint" / STATE
    if not path.exists():
        return None
    state = artifacts.read_json(path)
    if state.get("identity") != json.loads(json.dumps(cfg.identity())):
        return None
    return state


def run(cfg: RLConfig, run_dir: str | os.PathLike, threads: int | None = None, stop_after: int | None = None) -> Path:
    """Train one run to ``cfg.total_steps``, resuming from its last checkpoint if there is one.

    ``stop_after`` (tests) stops early after that many steps, like a killed process would,
    except that nothing after the last checkpoint is written.
    """
    import torch
    from stable_baselines3 import DDPG
    from stable_baselines3.common.callbacks import BaseCallback

    run_dir = Path(run_dir)
    if threads:
        torch.set_num_threads(threads)
    if (run_dir / RUN_MANIFEST).exists() and artifacts.read_json(run_dir / RUN_MANIFEST).get("params") == json.loads(json.dumps(cfg.identity())):
        return run_dir  # complete, same parameters
    check_il_checkpoint(cfg)
    state = _load_state(run_dir, cfg)
    if state is None and run_dir.exists():
        shutil.rmtree(run_dir)  # another configuration's (or an unfinished, checkpoint-less) run
    run_dir.mkdir(parents=True, exist_ok=True)
    from uarl.imitation import seed_everything
    from uarl.model import device

    seed_everything(cfg.seed)
    venv = make_vec_env(cfg)
    ckpt = run_dir / "checkpoint"
    if state is None:
        model = _new_model(cfg, venv)
        episodes, collisions, next_episode, recorded = [], [], 0, 0
    else:
        model = DDPG.load(ckpt / state["model"], env=venv, device=device(cfg.device))
        model.load_replay_buffer(ckpt / state["replay"])
        episodes = pd.read_csv(run_dir / EPISODES).to_dict("records") if state["episodes"] else []
        collisions = pd.read_csv(run_dir / COLLISIONS).to_dict("records") if state["collisions"] else []
        episodes, collisions = episodes[: state["episodes"]], collisions[: state["collisions"]]
        next_episode, recorded = state["next_episode"], state["recorded"]
        for f in (run_dir / "recorded").glob("ep_*.npz"):  # recorded after the checkpoint: will be re-recorded
            if int(f.stem[3:]) >= next_episode:
                f.unlink()
    logger = RunLogger(cfg, run_dir, episodes, collisions, next_episode, recorded)

    def checkpoint(step: int) -> None:
        logger.flush()
        model_name, replay_name = f"model_{step}.zip", f"replay_{step}.pkl"
        with artifacts.atomic_path(ckpt / model_name) as tmp:
            model.save(tmp.with_suffix(".zip"))
            os.replace(tmp.with_suffix(".zip"), tmp)
        with artifacts.atomic_path(ckpt / replay_name) as tmp:
            model.save_replay_buffer(tmp.with_suffix(".pkl"))
            os.replace(tmp.with_suffix(".pkl"), tmp)
        artifacts.write_json(ckpt / STATE, {
            "identity": cfg.identity(), "step": step, "model": model_name, "replay": replay_name,
            "episodes": len(logger.episodes), "collisions": len(logger.collisions),
            "next_episode": logger.next_episode, "recorded": logger.recorded,
        })
        for f in ckpt.iterdir():  # older checkpoints
            if f.name not in (model_name, replay_name, STATE) and not f.name.startswith("."):
                f.unlink()

    start = model.num_timesteps
    limit = cfg.total_steps if stop_after is None else min(cfg.total_steps, start + stop_after)
    t0 = time.perf_counter()

    class Callback(BaseCallback):
        def _on_step(self) -> bool:
            step = self.num_timesteps
            logger.step(step, self.locals["actions"], self.locals["new_obs"], self.locals["dones"], self.locals["infos"])
            if step // cfg.checkpoint_every > (step - cfg.n_envs) // cfg.checkpoint_every and step < cfg.total_steps:
                checkpoint(step)
            if step % (10 * cfg.n_envs) == 0:
                artifacts.write_json(run_dir / PROGRESS, {**logger.progress(step, cfg.total_steps), "sps": (step - start) / (time.perf_counter() - t0)})
            return step < limit

    if limit > start:
        model.learn(total_timesteps=limit - start, callback=Callback(), reset_num_timesteps=False, progress_bar=False)
    step = model.num_timesteps
    venv.close()
    if step < cfg.total_steps:  # stopped early (tests): leave the last checkpoint as it is
        return run_dir
    logger.flush()
    with artifacts.atomic_path(run_dir / "final_model.zip") as tmp:
        model.save(tmp.with_suffix(".zip"))
        os.replace(tmp.with_suffix(".zip"), tmp)
    artifacts.write_json(run_dir / PROGRESS, logger.progress(step, cfg.total_steps))
    artifacts.write_json(run_dir / RUN_MANIFEST, artifacts.manifest(
        "ddpg_run", cfg.identity(), cfg.seed, steps=step, resumed_from=(state or {}).get("step"), episodes=len(logger.episodes), collisions=len(logger.collisions),
        seconds=time.perf_counter() - t0))
    shutil.rmtree(ckpt, ignore_errors=True)  # the run is complete: the replay buffer is no longer needed
    return run_dir


def _run_job(args: tuple) -> str:
    cfg_dict, run_dir, threads = args
    return str(run(RLConfig(**cfg_dict), run_dir, threads=threads))


def run_all(cfgs: list[RLConfig], rl_dir: str | os.PathLike, workers: int = 0, progress: bool = True) -> list[Path]:
    """Every run as an independent process (up to ``workers``, 0 = one per core), with a bar each."""
    from tqdm import tqdm

    for c in cfgs:  # fail fast, before any process starts
        check_il_checkpoint(c)
    names = [c.name for c in cfgs]
    if len(set(names)) != len(names):
        raise ValueError(f"runs must be distinct (condition, seed) pairs: {names}")
    rl_dir = Path(rl_dir)
    cores = os.cpu_count() or 1
    workers = min(workers or cores, len(cfgs))
    threads = max(1, cores // workers)
    jobs = [(asdict(c), str(rl_dir / c.name), threads) for c in cfgs]
    bars = [tqdm(total=c.total_steps, desc=c.name, position=i, unit="step", disable=not progress, leave=True) for i, c in enumerate(cfgs)]
    ctx = mp.get_context("spawn")  # torch in the workers: no fork after torch has started threads
    with ctx.Pool(workers) as pool:
        pending = [pool.apply_async(_run_job, (j,)) for j in jobs]
        while True:
            for bar, c in zip(bars, cfgs):
                p = rl_dir / c.name / PROGRESS
                try:
                    info = artifacts.read_json(p)
                except (FileNotFoundError, json.JSONDecodeError):
                    continue
                bar.n = min(info["steps"], c.total_steps)
                bar.set_postfix(episodes=info["episodes"], collisions=info["collisions"], refresh=False)
                bar.refresh()
            if all(r.ready() for r in pending):
                break
            time.sleep(1.0)
        out = [Path(r.get()) for r in pending]  # re-raises a worker's exception
    for b in bars:
        b.close()
    return out


# --------------------------------------------------------------------------------------
# Reading the logs
# --------------------------------------------------------------------------------------
def load_logs(rl_dir: str | os.PathLike, complete_only: bool = True) -> tuple[pd.DataFrame, pd.DataFrame]:
    """All runs' episodes and collisions (one table each)."""
    rl_dir = Path(rl_dir)
    runs = sorted(d for d in rl_dir.iterdir() if d.is_dir() and (d / EPISODES).exists()) if rl_dir.exists() else []
    if complete_only:
        runs = [d for d in runs if (d / RUN_MANIFEST).exists()]
    if not runs:
        raise FileNotFoundError(f"no completed DDPG runs under {rl_dir}: run notebooks/04_ddpg first")
    episodes = pd.concat([pd.read_csv(d / EPISODES) for d in runs], ignore_index=True)
    collisions = pd.concat([pd.read_csv(d / COLLISIONS) for d in runs], ignore_index=True)
    return episodes, collisions


def load_recordings(run_dir: str | os.PathLike) -> list[dict]:
    out = []
    for f in sorted((Path(run_dir) / "recorded").glob("ep_*.npz")):
        with np.load(f) as z:
            rec = {k: z[k] for k in z.files if k != "meta"}
            rec.update(json.loads(str(z["meta"])))
        out.append(rec)
    return out


def random_policy_distance(maps, episodes_per_map: int, seed: int, image_size: int = 64, **env_kwargs) -> pd.DataFrame:
    """Episodes of a uniformly random policy on the same maps: the 'learned to drive' yardstick."""
    from uarl.sim import make_env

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
