"""What one run sees and is rewarded by: its risk estimator, its frozen encoder and its vector environment.

``make_vec_env`` stacks, over stable-baselines3's ``DummyVecEnv`` of the scenario (``uarl.scenario.sim``), the
risk-aware reward (``uarl.rl.reward``), the constraint where there is one (``uarl.rl.lagrangian``) and the
observation wrappers of the run's encoder (``uarl.rl.encoder``): the run, its evaluation and its demonstrations
(``uarl.rl.demos``) all see the road through it.
"""

from __future__ import annotations

from importlib import import_module
from pathlib import Path

from uarl import encoders
from uarl.pipeline import RunSpec
from uarl.plumbing import device
from uarl.risk.estimators import RiskContext, build


def make_estimator(spec: RunSpec):
    if spec.condition.risk is None:
        return None
    ctx = RiskContext(il_dir=Path(spec.input_dirs["imitation"]) if "imitation" in spec.input_dirs else None,
                      calibration_dir=Path(spec.input_dirs["calibration"]) if "calibration" in spec.input_dirs else None,
                      seed=spec.seed, device=spec.study.run.device)
    return build(spec.condition.risk.estimator, spec.condition.risk.params, ctx)


def make_encoder(spec: RunSpec):
    """The frozen encoder its registry entry names (``uarl.encoders``: ``frozen``), built for the run; None where the
    observation needs no network (``cnn``: the policy's own CNN; ``privileged``: the simulator's affordances)."""
    e = encoders.get(spec.study.algo.encoder)
    if e.frozen is None:
        return None
    module, attr = e.frozen.split(":")
    owner, fn = attr.split(".")
    return getattr(getattr(import_module(module), owner), fn)(spec)


def make_vec_env(spec: RunSpec, encoder=None, episode_starts: list[int] | None = None, wrap=None):
    """n_envs environments; env i drives ``train_maps[i % len(train_maps)]`` (every map equally). ``wrap(env, i)``:
    an outermost gym wrapper of env i (the demonstrations' episode seeds, ``uarl.rl.demos``).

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

    enc = encoders.get(spec.study.algo.encoder)
    privileged = enc.simulator

    def factory(m: str, i: int):
        def env():
            from uarl.rl.resume import Replayable

            e = Replayable(make_env(m, size, **kwargs))  # how the episode in flight came about: exact resumes
            if privileged:  # the reference: the simulator's affordances in the observation
                from uarl.rl.encoder import SimulatorAffordances

                e = SimulatorAffordances(e, spec.study.perception.affordances)
            if crn:  # common random numbers: episode k of env i has the same seed in every run of this seed
                from uarl.rl.crn import EpisodeSeeds

                e = EpisodeSeeds(e, spec.seed, i, starts[i])
            return wrap(e, i) if wrap is not None else e
        return env

    venv = DummyVecEnv([factory(m, i) for i, m in enumerate(spec.env_maps)])
    estimator = make_estimator(spec)
    if crn:  # its dropout masks from a torch stream of its own: the algorithm's stream is the paired runs'
        from uarl.rl.crn import private

        estimator = private(estimator, spec.seed, cuda=device(spec.study.run.device).type == "cuda")
    venv = RiskAwareVecReward(venv, spec.coefficients(), estimator, every=spec.study.run.risk_every,
                              aligned=spec.study.run.risk_schedule == "aligned")
    if spec.study.algo.lagrangian is not None:  # the collision cost as a constraint (uarl.rl.lagrangian)
        from uarl.rl import lagrangian

        venv = lagrangian.wrap(venv, spec.study.algo.lagrangian)
    if enc.affordances:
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
