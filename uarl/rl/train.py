"""DDPG runs of both conditions (paper §III-B, Algorithm 2), with logs and resumable checkpoints.

DDPG is stable-baselines3's (``uarl.rl.ddpg``: its update, with an optional critic-only warm-up
and pre-tanh penalty): state = (image, speed), action = (throttle/brake, steering), Gaussian
exploration noise, replay buffer, target networks with soft updates (tau). The image reaches
actor and critic as the frozen IL network's features (``ddpg.encoder: il_features``,
``uarl.rl.encoder``: MLPs on features + speed) or through an SB3 CNN trained end to end
(``encoder: cnn``, the reference).

A *run* is one (condition, seed). A condition is data (``uarl.config.Condition``): a name,
a risk estimator (``uarl.risk.estimators``) and ``l_risk``; every condition of a study shares every
other parameter. Env i of a run drives ``train_maps[i % len(train_maps)]``.

Files of a run, in its artifact folder ``build/<profile>/rl/<condition>_seed<k>-<key>/``:

* ``episodes.csv``   every training episode: return, length, distance, termination, mean
                     speed, mean g and mean raw risk signal, ...;
* ``collisions.csv`` every collision during training: step, episode, speed at impact (m/s),
                     what was hit;
* ``steps.parquet``  every step of every finished episode (zstd-compressed columns, ``STEP_COLUMNS``):
                     speed, action, g and raw signal, reward terms, gap and time to collision,
                     lateral offset, distance, termination (on the episode's last step), so that
                     later questions need no re-training;
* ``recorded/ep_XXXXX.npz`` per-step frames, g, signal, speed, action, gap and ttc of some episodes of
                     environment 0 (every ``record_every``-th, and those ending in a
                     collision with a parked car, up to ``max_recorded``);
* ``checkpoint/``    (staging only) model, replay buffer and ``state.json``, every
                     ``checkpoint_every`` steps. Logs are flushed together with each
                     checkpoint, so a run killed and started again resumes from its last
                     checkpoint and neither loses nor duplicates a logged episode or
                     collision (episodes in flight at the checkpoint are abandoned);
* ``diagnostics.csv`` every ``diagnostics_every`` steps: the executed actions (mean throttle,
                     braking and saturated fractions, mean |steering|) and, on a replay batch,
                     the critic's Q (mean, sd) and the actor's pre-tanh outputs and saturation;
* ``progress.json``  steps, episodes and collisions so far (read by the progress bars);
* ``manifest.json``  written last (with ``env_maps``, ``steps``, ``resumed_from`` and
                     ``cpu_ms_per_transition``, the CPU cost once updates run).
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import shutil
import time
from pathlib import Path

import numpy as np
import pandas as pd

from uarl import artifacts
from uarl.rl import algos
from uarl.rl.logs import (CHECKPOINT_DIR, COLLISIONS, DIAGNOSTICS, EPISODES, EVALUATION, PROGRESS, STATE, STEP_COLUMNS,  # noqa: F401
                       STEPS, read_steps, write_steps)
from uarl.pipeline import RunSpec, specs  # noqa: F401 - a run's specification lives with its identity




# --------------------------------------------------------------------------------------
# One run
# --------------------------------------------------------------------------------------
def make_estimator(spec: RunSpec):
    if spec.condition.risk is None:
        return None
    from pathlib import Path as _P

    from uarl.risk.estimators import RiskContext, build

    ctx = RiskContext(il_dir=_P(spec.input_dirs["imitation"]) if "imitation" in spec.input_dirs else None,
                      calibration_dir=_P(spec.input_dirs["calibration"]) if "calibration" in spec.input_dirs else None,
                      seed=spec.seed, device=spec.study.run.device)
    return build(spec.condition.risk.estimator, spec.condition.risk.params, ctx)


def make_encoder(spec: RunSpec):
    """The frozen encoder: the IL network's features (``il_features``), the perception network (``perception``);
    None for ``cnn`` and ``privileged`` (the simulator's affordances need no network)."""
    if spec.study.algo.encoder == "perception":
        from uarl.perception.model import PerceptionEncoder

        return PerceptionEncoder(spec.input_dirs["perception"], device=spec.study.run.device)
    if spec.study.algo.encoder != "il_features":
        return None
    from uarl.rl.encoder import ILFeatures

    return ILFeatures(spec.input_dirs["imitation"], device=spec.study.run.device, compile=spec.study.algo.encoder_compile,
                      dtype=spec.study.algo.encoder_dtype)


def make_vec_env(spec: RunSpec, encoder=None, episode_starts: list[int] | None = None):
    """n_envs environments; env i drives ``train_maps[i % len(train_maps)]`` (every map equally).

    Reward: the risk-aware reward of the run's condition (its estimator reads the images);
    then, with ``encoder: il_features``, the images are replaced by the IL features.
    """
    from stable_baselines3.common.vec_env import DummyVecEnv

    from uarl.rl.reward import RiskAwareVecReward
    from uarl.scenario.sim import make_env

    kwargs = spec.study.env.env_kwargs(spec.study.run.duration)
    size = spec.study.env.image_size
    crn = spec.study.run.common_random_numbers
    starts = episode_starts or [0] * len(spec.env_maps)

    privileged = spec.study.algo.encoder == "privileged"

    def factory(m: str, i: int):
        def env():
            from uarl.rl.resume import Replayable

            e = Replayable(make_env(m, size, **kwargs))  # how the episode in flight came about: exact resumes
            if privileged:  # the reference: the simulator's affordances in the observation
                from uarl.rl.encoder import SimulatorAffordances

                e = SimulatorAffordances(e)
            if crn:  # common random numbers: episode k of env i has the same seed in every run of this seed
                from uarl.rl.crn import EpisodeSeeds

                e = EpisodeSeeds(e, spec.seed, i, starts[i])
            return e
        return env

    venv = DummyVecEnv([factory(m, i) for i, m in enumerate(spec.env_maps)])
    estimator = make_estimator(spec)
    if crn:  # its dropout masks from a torch stream of its own: the algorithm's stream is the paired runs'
        from uarl.imitation.model import device
        from uarl.rl.crn import private

        estimator = private(estimator, spec.seed, cuda=device(spec.study.run.device).type == "cuda")
    venv = RiskAwareVecReward(venv, spec.coefficients(), estimator, every=spec.study.run.risk_every,
                              aligned=spec.study.run.risk_schedule == "aligned")
    if spec.study.algo.lagrangian is not None:  # the collision cost as a constraint (uarl.rl.lagrangian)
        from uarl.rl import lagrangian

        venv = lagrangian.wrap(venv, spec.study.algo.lagrangian)
    if spec.study.algo.encoder in ("perception", "privileged"):
        from uarl.rl.encoder import AffordanceObservation

        venv = AffordanceObservation(venv, encoder)
        if spec.study.algo.history > 1:
            from uarl.rl.encoder import AffordanceHistory

            venv = AffordanceHistory(venv, spec.study.algo.history)
    elif encoder is not None:
        from uarl.rl.encoder import FeatureObservation

        venv = FeatureObservation(venv, encoder)
    if spec.study.algo.previous_action:
        from uarl.rl.encoder import PreviousAction

        venv = PreviousAction(venv)
    return venv


POLICY = "policy.pt"
"""The final actor's weights (float32, the actor only: no critic, optimiser or replay buffer), in the record."""


def save_policy(model, spec: RunSpec, path: Path) -> None:
    """The actor's state dict as a torch archive written from memory (its bytes depend on the weights only, not
    on a temporary file's name)."""
    import io

    import torch

    buf = io.BytesIO()
    torch.save({"algo": spec.algo, "encoder": spec.study.algo.encoder,
                "state_dict": {k: v.detach().cpu().float() for k, v in model.actor.state_dict().items()}}, buf)
    with artifacts.atomic_path(path) as tmp:
        tmp.write_bytes(buf.getvalue())


def load_policy(spec: RunSpec, path: Path, venv=None):
    """A model of the run's algorithm whose actor holds the recorded final weights (``POLICY``), on the run's
    observation (``venv``: built from ``spec`` if not given); ``model.predict(obs, deterministic=True)`` then
    acts as the run's final policy did."""
    import torch

    blob = torch.load(path, map_location="cpu", weights_only=False)
    if blob["algo"] != spec.algo or blob["encoder"] != spec.study.algo.encoder:
        raise ValueError(f"{path}: a {blob['algo']} policy on {blob['encoder']}, not this run's {spec.algo} on "
                         f"{spec.study.algo.encoder}")
    venv = venv if venv is not None else make_vec_env(spec, make_encoder(spec))
    model = _new_model(spec, venv)
    model.actor.load_state_dict(blob["state_dict"])
    return model


def _estimator_of(venv):
    """The risk estimator inside a run's vector env (None without one)."""
    while venv is not None:
        if hasattr(venv, "estimator") and hasattr(venv, "every"):
            return venv.estimator
        venv = getattr(venv, "venv", None)
    return None


def _new_model(spec: RunSpec, venv):
    from uarl.imitation.model import device

    return algos.get(spec.algo).build(spec, venv, device(spec.study.run.device))


def _write_csv(df: pd.DataFrame, path: Path) -> None:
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
        _write_csv(pd.DataFrame(self.diagnostics), self.dir / DIAGNOSTICS)
        columns = (self.EPISODE_COLUMNS + (["episode_seed"] if self.spec.study.run.common_random_numbers else [])
                   + (["lagrange_multiplier"] if self.spec.study.algo.lagrangian is not None else []))
        _write_csv(pd.DataFrame(self.episodes, columns=columns), self.dir / EPISODES)
        _write_csv(pd.DataFrame(self.collisions, columns=self.COLLISION_COLUMNS), self.dir / COLLISIONS)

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


class _Stopped(Exception):
    """Raised by ``stop_after`` (tests): leaves the staging folder as a killed process would."""


def _load_state(staging: Path, key: str) -> dict | None:
    path = staging / CHECKPOINT_DIR / STATE
    if not path.exists():
        return None
    state = artifacts.read_json(path)
    return state if state.get("key") == key else None


def run(spec: RunSpec, threads: int | None = None, stop_after: int | None = None) -> Path:
    """Train one run to ``total_steps``, resuming from its last checkpoint if there is one.

    The run is built in its artifact's staging folder (locked: a second writer fails at
    once); checkpoints (model + replay buffer + log counts) every ``checkpoint_every``
    steps let a killed run resume without losing or duplicating a logged episode. On
    completion the checkpoint is deleted, the manifest (with ``env_maps``) is written last
    and the folder takes its final name. ``stop_after`` (tests) stops after that many
    steps, like a killed process, except that nothing after the last checkpoint is written.
    """
    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    from uarl.imitation.train import seed_everything
    from uarl.imitation.model import device
    from uarl.rl import crn

    if threads:
        torch.set_num_threads(threads)
    art = spec.artifact
    if art.is_valid():
        return art.dir  # complete, same identity
    run_cfg = spec.study.run
    t0 = time.perf_counter()
    facts: dict = {"env_maps": spec.env_maps}
    try:
        with art.build(resume=True, exclude=(CHECKPOINT_DIR,), facts=facts) as staging:
            state = _load_state(staging, art.key)
            if state is None:  # nothing to resume: start clean
                for f in staging.iterdir():
                    shutil.rmtree(f) if f.is_dir() else f.unlink()
            seed_everything(spec.seed)
            encoder = make_encoder(spec)
            venv = make_vec_env(spec, encoder, (state or {}).get("episode_seeds"))
            ckpt = staging / CHECKPOINT_DIR
            if state is None:
                model = _new_model(spec, venv)
                episodes, collisions, diagnostics, next_episode, recorded = [], [], [], 0, 0
            else:
                # an exact checkpoint goes on from the observation it stood at (its episodes are replayed below);
                # stable-baselines3's default would reset every environment (new episodes: the seeds shift)
                model = algos.get(spec.algo).load(ckpt / state["model"], env=venv, device=device(run_cfg.device),
                                                  force_reset="resume" not in state)
                model.load_replay_buffer(ckpt / state["replay"])
                episodes = pd.read_csv(staging / EPISODES).to_dict("records") if state["episodes"] else []
                collisions = pd.read_csv(staging / COLLISIONS).to_dict("records") if state["collisions"] else []
                episodes, collisions = episodes[: state["episodes"]], collisions[: state["collisions"]]
                diagnostics = pd.read_csv(staging / DIAGNOSTICS).to_dict("records")[: state.get("diagnostics", 0)] \
                    if state.get("diagnostics") else []
                next_episode, recorded = state["next_episode"], state["recorded"]
                steps_log = read_steps(staging / STEPS, state["steps"])
                if "resume" not in state:  # a checkpoint of before exact resumes: its episodes in flight restart
                    facts["resume"] = "episodes in flight restarted (not exact)"
                for f in (staging / "recorded").glob("ep_*.npz"):  # recorded after the checkpoint: will be re-recorded
                    if int(f.stem[3:]) >= next_episode:
                        f.unlink()
            before = float((state or {}).get("seconds", 0.0))  # earlier segments' wall time, up to their checkpoint
            logger = RunLogger(spec, staging, episodes, collisions, next_episode, recorded)
            logger.diagnostics = diagnostics
            if state is not None:
                logger.steps = steps_log
            if state is not None and "resume" in state:  # where every stream and episode stood (uarl.rl.resume)
                import pickle

                from uarl.rl import resume

                resume.restore(pickle.loads((ckpt / state["resume"]).read_bytes()), model, venv, _estimator_of(venv), logger)
                facts["resume"] = "exact"

            def checkpoint(step: int) -> None:
                logger.flush()
                model_name, replay_name = f"model_{step}.zip", f"replay_{step}.pkl"
                with artifacts.atomic_path(ckpt / model_name) as tmp:
                    model.save(tmp.with_suffix(".zip"))
                    os.replace(tmp.with_suffix(".zip"), tmp)
                with artifacts.atomic_path(ckpt / replay_name) as tmp:
                    model.save_replay_buffer(tmp.with_suffix(".pkl"))
                    os.replace(tmp.with_suffix(".pkl"), tmp)
                import pickle

                from uarl.rl import resume

                resume_name = f"resume_{step}.pkl"
                with artifacts.atomic_path(ckpt / resume_name) as tmp:
                    tmp.write_bytes(pickle.dumps(resume.capture(model, venv, _estimator_of(venv), logger)))
                artifacts.write_json(ckpt / STATE, {
                    "key": art.key, "step": step, "model": model_name, "replay": replay_name, "resume": resume_name,
                    "episodes": len(logger.episodes), "collisions": len(logger.collisions),
                    "diagnostics": len(logger.diagnostics), "next_episode": logger.next_episode, "recorded": logger.recorded,
                    "steps": len(logger.steps["step"]),
                    **({"episode_seeds": crn.counters(venv)} if spec.study.run.common_random_numbers else {}),
                    "seconds": before + time.perf_counter() - t0,  # wall time of every segment up to here
                })
                for f in ckpt.iterdir():  # older checkpoints
                    if f.name not in (model_name, replay_name, resume_name, STATE) and not f.name.startswith("."):
                        f.unlink()

            start = model.num_timesteps
            total, n_envs, every = run_cfg.total_steps, run_cfg.n_envs, run_cfg.checkpoint_every
            diag_every = run_cfg.diagnostics_every
            limit = total if stop_after is None else min(total, start + stop_after)

            learning_starts = spec.study.algo.learning_starts
            clock: dict = {}  # CPU time of this process once updates run (steady-state cost per transition)

            class Callback(BaseCallback):
                def _on_step(self) -> bool:
                    step = self.num_timesteps
                    if step >= learning_starts + n_envs and "cpu0" not in clock:
                        clock.update(cpu0=time.process_time(), step0=step)
                    logger.step(step, self.locals["actions"], self.locals["new_obs"], self.locals["dones"], self.locals["infos"])
                    if step // diag_every > (step - n_envs) // diag_every:
                        logger.diagnose(step, model)
                    if step % (10 * n_envs) == 0:
                        artifacts.write_json(staging / PROGRESS, {**logger.progress(step, total),
                                                                  "sps": (step - start) / (time.perf_counter() - t0)})
                    return step < limit

            # learn in segments that end at the checkpoints: between two calls of learn the last transition is
            # stored and its update done, so a checkpoint there is a state the run passes through (exact resumes)
            while model.num_timesteps < limit:
                target = min(limit, (model.num_timesteps // every + 1) * every)
                model.learn(total_timesteps=target - model.num_timesteps, callback=Callback(), reset_num_timesteps=False,
                            progress_bar=False)
                if model.num_timesteps < min(limit, total) and model.num_timesteps >= target:
                    checkpoint(model.num_timesteps)
            step = model.num_timesteps
            venv.close()
            if step < total:
                raise _Stopped
            logger.flush()
            if run_cfg.eval_episodes_per_map > 0:  # the final policy, deterministic, on the fixed evaluation episodes
                from uarl.rl.competence import evaluate_agent

                _write_csv(evaluate_agent(spec, model, encoder), staging / EVALUATION)
            with artifacts.atomic_path(staging / "final_model.zip") as tmp:
                model.save(tmp.with_suffix(".zip"))
                os.replace(tmp.with_suffix(".zip"), tmp)
            if spec.study.algo.encoder != "cnn":  # the final actor travels with the record (an MLP: tens of KB)
                save_policy(model, spec, staging / POLICY)
            artifacts.write_json(staging / PROGRESS, {k: v for k, v in logger.progress(step, total).items() if k != "pid"})
            facts.update(steps=step, resumed_from=(state or {}).get("step"), episodes=len(logger.episodes),
                         collisions=len(logger.collisions), seconds=before + time.perf_counter() - t0,
                         segment_seconds=time.perf_counter() - t0)
            if "cpu0" in clock and step > clock["step0"]:  # this sitting's steady state (after learning_starts)
                facts["cpu_ms_per_transition"] = 1000 * (time.process_time() - clock["cpu0"]) / (step - clock["step0"])
    except _Stopped:
        return art.staging
    return art.dir


def _run_job(args: tuple) -> str:
    spec, threads = args
    return str(run(spec, threads=threads))


def _poll_bars(bars, runs, total: int) -> None:
    for bar, r in zip(bars, runs):
        for p in (r.artifact.staging / PROGRESS, r.artifact.dir / PROGRESS):
            try:
                info = artifacts.read_json(p)
            except (FileNotFoundError, json.JSONDecodeError):
                continue
            bar.n = min(info["steps"], total)
            bar.set_postfix(episodes=info["episodes"], collisions=info["collisions"], refresh=False)
            bar.refresh()


def compiles(spec: RunSpec) -> list[str]:
    """The parameters of a run that ask for compiled code (``algo.encoder_compile``, an estimator's ``compile``)."""
    out = ["algo.encoder_compile"] if spec.study.algo.encoder == "il_features" and spec.study.algo.encoder_compile else []
    if spec.condition.risk is not None and spec.condition.risk.params.get("compile"):
        out.append(f"conditions.{spec.condition.name}.risk.params.compile")
    return out


def bf16_params(spec: RunSpec) -> list[str]:
    """The parameters of a run that ask for bf16 convolutions (``algo.encoder_dtype``, an estimator's ``dtype``)."""
    out = ["algo.encoder_dtype"] if spec.study.algo.encoder == "il_features" and spec.study.algo.encoder_dtype == "bfloat16" else []
    if spec.condition.risk is not None and spec.condition.risk.params.get("dtype") == "bfloat16":
        out.append(f"conditions.{spec.condition.name}.risk.params.dtype")
    return out


def preflight(runs: list[RunSpec]) -> None:
    """What would fail every run a few seconds in, refused before any starts (one line naming the parameter);
    what would only make them slow (bf16 asked for on a device without bf16 units), said in one warning."""
    import warnings

    import torch

    from uarl import artifacts
    from uarl.imitation.model import require_compiler
    from uarl.precision import native_bf16

    asked = sorted({p for r in runs for p in compiles(r)})
    if asked and not (torch.cuda.is_available() and runs[0].study.run.device != "cpu"):
        require_compiler(", ".join(asked) + " = true")
    slow = sorted({p for r in runs for p in bf16_params(r)})
    if slow and not native_bf16(runs[0].study.run.device):
        warnings.warn(f"{', '.join(slow)} = bfloat16 on a device without bf16 units ({artifacts.machine()['cpu'] or 'this CPU'}): "
                      "emulated, ~6x slower than float32 (measured on an AMD EPYC with AVX2 only); 'auto' picks float32 "
                      "here (another precision: other runs, other keys)", stacklevel=2)


def run_all(runs: list[RunSpec], workers: int = 0, progress: bool = True, backend: str = "local",
            address: str | None = None, max_retries: int = 3) -> list[Path]:
    """Every run as an independent task, with a progress bar each; returns the run folders.

    ``backend="local"``: a process pool on this machine (up to ``workers``, 0 = one per
    core); workers die with the notebook process (PR_SET_PDEATHSIG). ``backend="ray"``: one
    Ray task per run with one CPU (one GPU where the run's device is CUDA): a local Ray
    instance, or the cluster at ``address`` (``ray start --head`` / ``ray start --address``;
    the build folder must be the same shared path on every node). A task whose worker dies
    is retried (``max_retries``) and resumes from its run's last checkpoint. Both backends
    run the same ``run(spec)``: same identities, same logs.
    """
    from tqdm import tqdm

    names = [r.artifact.dir.name for r in runs]
    if len(set(names)) != len(names):
        raise ValueError(f"runs must be distinct: {names}")
    if backend not in ("local", "ray"):
        raise ValueError(f"backend={backend!r}: allowed 'local' or 'ray'")
    if not runs:
        return []
    preflight(runs)
    total = runs[0].study.run.total_steps
    bars = [tqdm(total=total, desc=r.name, position=i, unit="step", disable=not progress, leave=True) for i, r in enumerate(runs)]
    try:
        if backend == "ray":
            out = _run_all_ray(runs, bars, total, address, max_retries)
        else:
            out = _run_all_local(runs, bars, total, workers)
    finally:
        for b in bars:
            b.close()
    return out


def _run_all_local(runs, bars, total: int, workers: int) -> list[Path]:
    from uarl.scenario.data import die_with_parent

    cores = os.cpu_count() or 1
    workers = min(workers or cores, len(runs))
    threads = max(1, cores // workers)
    ctx = mp.get_context("spawn")  # torch in the workers: no fork after torch has started threads
    with ctx.Pool(workers, initializer=die_with_parent) as pool:
        pending = [pool.apply_async(_run_job, ((r, threads),)) for r in runs]
        while True:
            _poll_bars(bars, runs, total)
            if all(p.ready() for p in pending):
                break
            time.sleep(1.0)
        out = [Path(p.get()) for p in pending]  # re-raises a worker's exception
    _poll_bars(bars, runs, total)
    return out


LOCAL_RAY_SYSTEM_CONFIG = {"health_check_failure_threshold": 60, "health_check_period_ms": 5000,
                           "health_check_timeout_ms": 30000}
"""A local Ray instance's node health check, relaxed: with every core busy training, the default
detector (5 missed checks of 3 s) once marked this machine's own raylet dead mid-run
(``LocalRayletDiedError`` in a full test run beside training). A local node cannot be lost to the
network; a worker's death is still seen at once (its socket), so retries are not slowed."""

RAY_NODES: dict[str, str] = {}
"""Run folder name -> the Ray node that finished it (the last ``run_all`` with the Ray backend)."""


def _ray_job(spec: RunSpec) -> tuple[str, str]:
    import ray

    from uarl.scenario.data import die_with_parent

    die_with_parent()
    return str(run(spec, threads=1)), ray.get_runtime_context().get_node_id()


def _run_all_ray(runs, bars, total: int, address: str | None, max_retries: int) -> list[Path]:
    import contextlib

    import ray

    from uarl.reaper import Reaper

    started = not ray.is_initialized()
    # a local Ray instance's daemons would outlive a kill -9 of this process: a watchdog reaps them
    with (Reaper() if started and address is None else contextlib.nullcontext()) as reaper:
        if started:
            # the package travels to the workers through the working directory only on a cluster;
            # locally the workers import it from this environment like the notebook does
            local = {"_system_config": LOCAL_RAY_SYSTEM_CONFIG} if address is None else {}
            ray.init(address=address, include_dashboard=False, log_to_driver=False, configure_logging=False,
                     runtime_env={"env_vars": {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}}, **local)
            if reaper is not None:
                reaper.mark(ray._private.worker._global_node.get_session_dir_path())
        return _ray_tasks(ray, runs, bars, total, max_retries, started)


def _ray_tasks(ray, runs, bars, total: int, max_retries: int, started: bool) -> list[Path]:
    from uarl.imitation.model import device

    try:
        gpus = 1 if device(runs[0].study.run.device).type == "cuda" else 0
        task = ray.remote(num_cpus=1, num_gpus=gpus, max_retries=max_retries)(_ray_job)
        pending = {task.remote(r): i for i, r in enumerate(runs)}
        out: list[Path | None] = [None] * len(runs)
        while pending:
            done, _ = ray.wait(list(pending), num_returns=len(pending), timeout=1.0)
            for ref in done:
                i = pending.pop(ref)
                path, node = ray.get(ref)  # re-raises a task's exception
                out[i] = Path(path)
                RAY_NODES[runs[i].artifact.dir.name] = node
            _poll_bars(bars, runs, total)
    finally:
        if started:
            ray.shutdown()
    for r, p in zip(runs, out):
        if not r.artifact.is_valid():
            raise artifacts.ArtifactError(f"{r.name}: the Ray task finished but {r.artifact.dir} is not a valid run here: "
                                          "on a cluster the build folder must be one shared path on every node")
    return [p for p in out if p is not None]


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


def learned_check(episodes: pd.DataFrame, random_ref: pd.DataFrame, total_steps: int, bar: float = 3.0) -> pd.DataFrame:
    """Per run: mean distance per episode in the last tenth of training against ``bar`` x the random policy's."""
    rows = []
    ref = float(random_ref["distance"].mean())
    for (cond, s), ep in episodes.groupby(["condition", "seed"], sort=False):
        last = ep[ep["end_step"] > 0.9 * total_steps]
        rows.append({"condition": cond, "seed": s, "episodes": len(ep), "last_tenth_episodes": len(last),
                     "last_tenth_mean_distance": last["distance"].mean(), "random_mean_distance": ref})
    out = pd.DataFrame(rows)
    out["ratio_to_random"] = out["last_tenth_mean_distance"] / ref
    out["learned_to_drive"] = out["ratio_to_random"] >= bar
    return out


def train_and_record(todo, runs, *, poll_s: float = 20.0, **run_all_kwargs) -> None:
    """Train ``todo`` (``run_all``) and export every run of ``runs`` to its record as soon as
    it is complete (a watcher thread, every ``poll_s`` seconds, and once at the end), so that a
    study cut short (a session that ends, a machine taken back) keeps every run that finished."""
    import threading

    from uarl import records

    done: set[str] = set()  # exported in this call: not hashed again at every poll

    def export_finished() -> None:
        for r in runs:
            name = r.artifact.dir.name
            if name not in done and r.record_root is not None and r.artifact.is_valid():
                records.export(r)
                done.add(name)

    stop = threading.Event()

    def watch() -> None:
        while not stop.wait(poll_s):
            try:
                export_finished()
            except Exception:  # noqa: BLE001 - a failed copy is retried at the next poll and at the end
                pass

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    try:
        if todo:
            run_all(todo, **run_all_kwargs)
    finally:
        stop.set()
        watcher.join()
        export_finished()
