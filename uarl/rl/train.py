"""The RL runs of every condition (paper §III-B, Algorithm 2), with logs and resumable checkpoints.

The algorithm is the registry's (``uarl.rl.algos``: DDPG, the paper's, TD3 or SAC; DDPG with the stabilisers and
the demonstration options of ``uarl.rl.ddpg``): action = (throttle/brake, steering), exploration noise, replay
buffer, target networks with soft updates (tau). What the agent sees is its encoder's (``uarl.encoders``): the
frozen IL network's features, the perception network's affordances, the simulator's (the reference) or an SB3 CNN
on the image; the vector environment that shows it and pays the reward is ``uarl.rl.envs``. With
``algo.demonstrations`` the run first attaches the expert's demonstrations (``uarl.rl.demos``), clones its actor
and warms its critic on them (``pretraining.csv``).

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

import io
import os
import pickle
import shutil
import time
from pathlib import Path

import pandas as pd

from uarl import artifacts, encoders
from uarl.pipeline import RunSpec, specs  # noqa: F401 - a run's specification lives with its identity
from uarl.plumbing import device, seed_everything
from uarl.rl import algos, demos
from uarl.rl.envs import make_encoder, make_estimator, make_vec_env  # noqa: F401 - a run's environment, re-exported
from uarl.rl.logs import (CHECKPOINT_DIR, COLLISIONS, DIAGNOSTICS, EPISODES, EVALUATION, PROGRESS, STATE,  # noqa: F401
                          STEP_COLUMNS, STEPS, read_steps, write_steps)
from uarl.rl.runlog import RunLogger, replay_diagnostics, write_csv  # noqa: F401 - the logger of one run


# --------------------------------------------------------------------------------------
# One run
# --------------------------------------------------------------------------------------
POLICY = "policy.pt"
"""The final actor's weights (float32, the actor only: no critic, optimiser or replay buffer), in the record."""


def save_policy(model, spec: RunSpec, path: Path) -> None:
    """The actor's state dict as a torch archive written from memory (its bytes depend on the weights only, not
    on a temporary file's name)."""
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


PRETRAINING = "pretraining.csv"
"""With demonstrations: the cloning loss of every epoch and the critic's loss of every warm-up step."""


def attach(spec: RunSpec, model, encoder, facts: dict):
    """The run's demonstrations (built if they are not there: ``uarl.rl.demos``) attached to ``model``."""
    art = demos.demonstrations(spec, encoder)
    facts["demonstrations"] = art.dir.name
    o = spec.study.algo.demonstrations
    model.attach_demonstrations(demos.load(art.dir), spec.coefficients(), o, spec.seed)
    return art


def pretrain(spec: RunSpec, model, encoder, staging: Path, facts: dict) -> None:
    """Before the first RL step: attach the demonstrations, clone the actor, warm the critic (``uarl.rl.ddpg``)."""
    attach(spec, model, encoder, facts)
    o = spec.study.algo.demonstrations
    clone = model.clone(o.clone_epochs, o.clone_lr, o.clone_batch, spec.seed) if o.clone_epochs else []
    critic = model.warm_critic(o.critic_warmup)
    rows = [{"phase": "clone", "step": i + 1, "loss": v} for i, v in enumerate(clone)]
    rows += [{"phase": "critic_warmup", "step": i + 1, "loss": v} for i, v in enumerate(critic)]
    write_csv(pd.DataFrame(rows, columns=["phase", "step", "loss"]), staging / PRETRAINING)


def _estimator_of(venv):
    """The risk estimator inside a run's vector env (None without one)."""
    while venv is not None:
        if hasattr(venv, "estimator") and hasattr(venv, "every"):
            return venv.estimator
        venv = getattr(venv, "venv", None)
    return None


def _new_model(spec: RunSpec, venv):
    return algos.get(spec.algo).new(spec, venv, device(spec.study.run.device))


class _Stopped(Exception):
    """Raised by ``stop_after`` (tests): leaves the staging folder as a killed process would."""


def _load_state(staging: Path, key: str) -> dict | None:
    path = staging / CHECKPOINT_DIR / STATE
    if not path.exists():
        return None
    state = artifacts.read_json(path)
    return state if state.get("key") == key else None


class RunState:
    """One run between its checkpoints: the model, its vector env and encoder, the logger, and where the run
    stood when this sitting opened it (``resumed``: the checkpoint's ``state.json``, None for a fresh run).

    ``open`` builds it fresh or from the last checkpoint (every random stream restored: ``uarl.rl.resume``),
    ``learn`` trains in segments that end at the checkpoints, ``checkpoint`` writes one, ``finish`` writes what a
    finished run keeps (evaluation, final model and actor, the manifest's facts)."""

    def __init__(self, spec: RunSpec, staging: Path, facts: dict, resumed: dict | None, model, venv, encoder,
                 logger: RunLogger, t0: float) -> None:
        self.spec, self.staging, self.facts, self.resumed = spec, staging, facts, resumed
        self.model, self.venv, self.encoder, self.logger = model, venv, encoder, logger
        self.t0 = t0  # when this sitting started (its wall time: the manifest's seconds)
        self.before = float((resumed or {}).get("seconds", 0.0))  # earlier segments' wall time, up to their checkpoint
        self.start = model.num_timesteps
        self.clock: dict = {}  # CPU time of this process once updates run (steady-state cost per transition)

    @property
    def ckpt(self) -> Path:
        return self.staging / CHECKPOINT_DIR

    @classmethod
    def open(cls, spec: RunSpec, staging: Path, facts: dict, t0: float) -> "RunState":
        state = _load_state(staging, spec.artifact.key)
        if state is None:  # nothing to resume: start clean
            for f in staging.iterdir():
                shutil.rmtree(f) if f.is_dir() else f.unlink()
        seed_everything(spec.seed)
        encoder = make_encoder(spec)
        venv = make_vec_env(spec, encoder, (state or {}).get("episode_seeds"))
        ckpt = staging / CHECKPOINT_DIR
        if state is None:
            model = _new_model(spec, venv)
            if spec.study.algo.demonstrations is not None:  # cloned and its critic warmed before any RL step
                pretrain(spec, model, encoder, staging, facts)
            logger = RunLogger(spec, staging, [], [], 0, 0)
            logger.diagnostics = []
            return cls(spec, staging, facts, None, model, venv, encoder, logger, t0)
        # an exact checkpoint goes on from the observation it stood at (its episodes are replayed below);
        # stable-baselines3's default would reset every environment (new episodes: the seeds shift)
        model = algos.get(spec.algo).load(ckpt / state["model"], env=venv, device=device(spec.study.run.device),
                                          force_reset="resume" not in state)
        model.load_replay_buffer(ckpt / state["replay"])
        if spec.study.algo.demonstrations is not None:  # the buffer again; its generator's state from the checkpoint
            attach(spec, model, encoder, facts)
        episodes = pd.read_csv(staging / EPISODES).to_dict("records") if state["episodes"] else []
        collisions = pd.read_csv(staging / COLLISIONS).to_dict("records") if state["collisions"] else []
        episodes, collisions = episodes[: state["episodes"]], collisions[: state["collisions"]]
        diagnostics = pd.read_csv(staging / DIAGNOSTICS).to_dict("records")[: state.get("diagnostics", 0)] \
            if state.get("diagnostics") else []
        steps_log = read_steps(staging / STEPS, state["steps"])
        if "resume" not in state:  # a checkpoint of before exact resumes: its episodes in flight restart
            facts["resume"] = "episodes in flight restarted (not exact)"
        for f in (staging / "recorded").glob("ep_*.npz"):  # recorded after the checkpoint: will be re-recorded
            if int(f.stem[3:]) >= state["next_episode"]:
                f.unlink()
        logger = RunLogger(spec, staging, episodes, collisions, state["next_episode"], state["recorded"])
        logger.diagnostics = diagnostics
        logger.steps = steps_log
        rs = cls(spec, staging, facts, state, model, venv, encoder, logger, t0)
        if "resume" in state:  # where every stream and episode stood (uarl.rl.resume)
            from uarl.rl import resume

            resume.restore(pickle.loads((ckpt / state["resume"]).read_bytes()), model, venv, _estimator_of(venv), logger)
            facts["resume"] = "exact"
        rs.start = model.num_timesteps
        return rs

    def checkpoint(self, step: int) -> None:
        from uarl.rl import crn, resume

        model, ckpt = self.model, self.ckpt
        self.logger.flush()
        model_name, replay_name, resume_name = f"model_{step}.zip", f"replay_{step}.pkl", f"resume_{step}.pkl"
        with artifacts.atomic_path(ckpt / model_name) as tmp:
            model.save(tmp.with_suffix(".zip"))
            os.replace(tmp.with_suffix(".zip"), tmp)
        with artifacts.atomic_path(ckpt / replay_name) as tmp:
            model.save_replay_buffer(tmp.with_suffix(".pkl"))
            os.replace(tmp.with_suffix(".pkl"), tmp)
        with artifacts.atomic_path(ckpt / resume_name) as tmp:
            tmp.write_bytes(pickle.dumps(resume.capture(model, self.venv, _estimator_of(self.venv), self.logger)))
        lg = self.logger
        artifacts.write_json(ckpt / STATE, {
            "key": self.spec.artifact.key, "step": step, "model": model_name, "replay": replay_name, "resume": resume_name,
            "episodes": len(lg.episodes), "collisions": len(lg.collisions),
            "diagnostics": len(lg.diagnostics), "next_episode": lg.next_episode, "recorded": lg.recorded,
            "steps": len(lg.steps["step"]),
            **({"episode_seeds": crn.counters(self.venv)} if self.spec.study.run.common_random_numbers else {}),
            "seconds": self.before + time.perf_counter() - self.t0,  # wall time of every segment up to here
        })
        for f in ckpt.iterdir():  # older checkpoints
            if f.name not in (model_name, replay_name, resume_name, STATE) and not f.name.startswith("."):
                f.unlink()

    def _callback(self, limit: int):
        from stable_baselines3.common.callbacks import BaseCallback

        rs, run_cfg = self, self.spec.study.run
        n_envs, diag_every, total = run_cfg.n_envs, run_cfg.diagnostics_every, run_cfg.total_steps
        learning_starts = self.spec.study.algo.learning_starts

        class Callback(BaseCallback):
            def _on_step(self) -> bool:
                step = self.num_timesteps
                if step >= learning_starts + n_envs and "cpu0" not in rs.clock:
                    rs.clock.update(cpu0=time.process_time(), step0=step)
                rs.logger.step(step, self.locals["actions"], self.locals["new_obs"], self.locals["dones"], self.locals["infos"])
                if step // diag_every > (step - n_envs) // diag_every:
                    rs.logger.diagnose(step, rs.model)
                if step % (10 * n_envs) == 0:
                    artifacts.write_json(rs.staging / PROGRESS, {**rs.logger.progress(step, total),
                                                                 "sps": (step - rs.start) / (time.perf_counter() - rs.t0)})
                return step < limit

        return Callback()

    def learn(self, limit: int) -> int:
        """Train to ``limit`` transitions in segments that end at the checkpoints: between two calls of learn the
        last transition is stored and its update done, so a checkpoint there is a state the run passes through
        (exact resumes). Returns the transitions done."""
        model, every, total = self.model, self.spec.study.run.checkpoint_every, self.spec.study.run.total_steps
        while model.num_timesteps < limit:
            target = min(limit, (model.num_timesteps // every + 1) * every)
            model.learn(total_timesteps=target - model.num_timesteps, callback=self._callback(limit),
                        reset_num_timesteps=False, progress_bar=False)
            if model.num_timesteps < min(limit, total) and model.num_timesteps >= target:
                self.checkpoint(model.num_timesteps)
        return model.num_timesteps

    def finish(self, step: int) -> None:
        """What a finished run keeps: its logs, the final policy's evaluation, the final model and actor, and the
        manifest's facts (the checkpoint folder is left out of the record by the artifact)."""
        spec, staging, model, lg = self.spec, self.staging, self.model, self.logger
        lg.flush()
        if spec.study.run.eval_episodes_per_map > 0:  # the final policy, deterministic, on the fixed evaluation episodes
            from uarl.rl.competence import evaluate_agent

            write_csv(evaluate_agent(spec, model, self.encoder), staging / EVALUATION)
        with artifacts.atomic_path(staging / "final_model.zip") as tmp:
            model.save(tmp.with_suffix(".zip"))
            os.replace(tmp.with_suffix(".zip"), tmp)
        if not encoders.get(spec.study.algo.encoder).image_policy:  # the final actor travels with the record (tens of KB)
            save_policy(model, spec, staging / POLICY)
        total = spec.study.run.total_steps
        artifacts.write_json(staging / PROGRESS, {k: v for k, v in lg.progress(step, total).items() if k != "pid"})
        self.facts.update(steps=step, resumed_from=(self.resumed or {}).get("step"), episodes=len(lg.episodes),
                          collisions=len(lg.collisions), seconds=self.before + time.perf_counter() - self.t0,
                          segment_seconds=time.perf_counter() - self.t0)
        if "cpu0" in self.clock and step > self.clock["step0"]:  # this sitting's steady state (after learning_starts)
            self.facts["cpu_ms_per_transition"] = 1000 * (time.process_time() - self.clock["cpu0"]) / (step - self.clock["step0"])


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

    if threads:
        torch.set_num_threads(threads)
    art = spec.artifact
    if art.is_valid():
        return art.dir  # complete, same identity
    t0, facts = time.perf_counter(), {"env_maps": spec.env_maps}
    try:
        with art.build(resume=True, exclude=(CHECKPOINT_DIR,), facts=facts) as staging:
            rs = RunState.open(spec, staging, facts, t0)
            total = spec.study.run.total_steps
            step = rs.learn(total if stop_after is None else min(total, rs.start + stop_after))
            rs.venv.close()
            if step < total:
                raise _Stopped
            rs.finish(step)
    except _Stopped:
        return art.staging
    return art.dir
