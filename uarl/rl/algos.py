"""The RL algorithms behind one registry: every consumer (training, resume, the policy rollouts of
06) builds and loads an agent through ``ALGOS[name]``, never through a class it imports itself.

The paper's algorithm, and the default, is DDPG (``uarl.rl.ddpg``: stable-baselines3's DDPG with an
optional critic warm-up and pre-tanh penalty); TD3 and SAC are stable-baselines3's, chosen with
``algo.name`` (``uarl.config.AlgoConfig``). An algorithm's behaviour version is the component
``algo.<name>`` of ``uarl.behaviour``; its options and how it explores are declared in ``uarl.algorithms``
(which the configuration reads without importing this module).
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import import_module
from typing import Callable

import numpy as np

from uarl import algorithms, encoders

DEFAULT = algorithms.DEFAULT


def _policy_kwargs(a) -> dict:
    if encoders.get(a.encoder).image_policy:
        return {"net_arch": list(a.net_arch), "features_extractor_kwargs": {"cnn_output_dim": a.cnn_features},
                "share_features_extractor": a.share_features_extractor}
    return {"net_arch": list(a.net_arch)}


def _common(spec, venv, device) -> dict:
    a = spec.study.algo
    return dict(policy="MultiInputPolicy", env=venv, learning_rate=a.learning_rate, buffer_size=a.buffer_size,
                learning_starts=a.learning_starts, batch_size=a.batch_size, tau=a.tau, gamma=a.gamma, train_freq=1,
                gradient_steps=a.gradient_steps, policy_kwargs=_policy_kwargs(a), seed=spec.seed, device=device, verbose=0)


def _noise(spec, venv):
    from stable_baselines3.common.noise import NormalActionNoise

    a, n_actions = spec.study.algo, venv.action_space.shape[0]
    if spec.study.run.common_random_numbers:  # a stream of its own, seeded by the run's seed alone
        from uarl.rl.crn import StreamNoise

        return StreamNoise(spec.seed, a.action_noise * np.ones(n_actions), a.noise_correlation)
    if a.noise_correlation:
        from uarl.rl.crn import CorrelatedNoise

        return CorrelatedNoise(a.action_noise * np.ones(n_actions), a.noise_correlation)
    return NormalActionNoise(np.zeros(n_actions), a.action_noise * np.ones(n_actions))


def _ddpg(spec, venv, device):
    from uarl.rl.ddpg import DDPG

    a = spec.study.algo
    return DDPG(**_common(spec, venv, device), action_noise=_noise(spec, venv), actor_warmup=a.actor_warmup,
                preact_l2=a.preact_l2)


def _td3(spec, venv, device):
    from stable_baselines3 import TD3

    a = spec.study.algo
    return TD3(**_common(spec, venv, device), action_noise=_noise(spec, venv), policy_delay=a.policy_delay,
               target_policy_noise=a.target_policy_noise, target_noise_clip=a.target_noise_clip)


def _sac(spec, venv, device):
    from stable_baselines3 import SAC

    a = spec.study.algo
    return SAC(**_common(spec, venv, device), ent_coef=a.ent_coef if a.ent_coef == "auto" else float(a.ent_coef))


def quiet(model):
    """``model`` with a logger that writes nowhere: stable-baselines3's default makes an empty ``SB3-<time>`` folder in
    the system's temporary folder at every ``learn`` call (one per training chunk of a run); the run's own logs are
    its files (``uarl.rl.runlog``)."""
    from stable_baselines3.common.logger import Logger

    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


def _deterministic_actor(model, obs):
    """DDPG/TD3: the actor's pre-tanh output (its ``mu`` ends with the tanh)."""
    actor = model.actor
    return actor.mu[:-1](actor.extract_features(obs, actor.features_extractor))


def _sac_actor(model, obs):
    """SAC: the mean of the squashed Gaussian before its tanh."""
    actor = model.actor
    return actor.mu(actor.latent_pi(actor.extract_features(obs, actor.features_extractor)))


@dataclass(frozen=True)
class Algorithm:
    name: str
    cls_path: str
    """``module:Class`` of the stable-baselines3-style class (``.load(path, env=, device=)``)."""
    build: Callable
    """``build(spec, venv, device)``: a new agent for one run (``uarl.pipeline.RunSpec``)."""
    pre_tanh: Callable
    """``pre_tanh(model, obs)``: the deterministic action before its tanh, on a batch of observations
    (torch tensors), for the diagnostics."""

    @property
    def declared(self) -> algorithms.Algorithm:
        """What the registry declares of it (``uarl.algorithms``: its options, how it explores)."""
        return algorithms.get(self.name)

    @property
    def explores_by_noise(self) -> bool:
        """Exploration by added Gaussian noise (``algo.action_noise``); SAC explores by its own policy."""
        return self.declared.explores_by_noise

    @property
    def component(self) -> str:
        return f"algo.{self.name}"

    def new(self, spec, venv, device):
        """A new agent for one run, logging nowhere outside the run's folder (``quiet``)."""
        return quiet(self.build(spec, venv, device))

    def cls(self):
        module, name = self.cls_path.split(":")
        return getattr(import_module(module), name)

    def load(self, path, **kwargs):
        return quiet(self.cls().load(path, **kwargs))


ALGOS: dict[str, Algorithm] = {
    "ddpg": Algorithm("ddpg", "uarl.rl.ddpg:DDPG", _ddpg, _deterministic_actor),
    "td3": Algorithm("td3", "stable_baselines3:TD3", _td3, _deterministic_actor),
    "sac": Algorithm("sac", "stable_baselines3:SAC", _sac, _sac_actor),
}
"""How each declared algorithm (``uarl.algorithms.ALGORITHMS``) is built and loaded, by the same names."""


def get(name: str = DEFAULT) -> Algorithm:
    algorithms.get(name)  # an unknown name refused by the registry, naming the allowed ones
    return ALGOS[name]
