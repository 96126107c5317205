"""The RL runs of every condition (paper §III-B, Algorithm 2), with logs and resumable checkpoints.

The algorithm is the registry's (``uarl.rl.algos``: DDPG, the paper's, TD3 or SAC). DDPG is stable-baselines3's (``uarl.rl.ddpg``: its update, with an optional critic-only warm-up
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

import os
import shutil
import time
from pathlib import Path

import pandas as pd

from uarl import artifacts
from uarl.rl import algos
from uarl.rl.logs import (CHECKPOINT_DIR, COLLISIONS, DIAGNOSTICS, EPISODES, EVALUATION, PROGRESS, STATE, STEP_COLUMNS,  # noqa: F401
                       STEPS, read_steps, write_steps)
from uarl.pipeline import RunSpec, specs  # noqa: F401 - a run's specification lives with its identity
from uarl.rl.runlog import RunLogger, replay_diagnostics, write_csv  # noqa: F401 - the logger of one run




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
        from uarl.plumbing import device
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
    from uarl.plumbing import device

    return algos.get(spec.algo).build(spec, venv, device(spec.study.run.device))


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

    from uarl.plumbing import seed_everything
    from uarl.plumbing import device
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

                write_csv(evaluate_agent(spec, model, encoder), staging / EVALUATION)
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


