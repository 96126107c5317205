"""The RL algorithms behind one registry: every consumer (training, resume, the policy rollouts of
06) builds and loads an agent through ``ALGOS[name]``, never through a class it imports itself.

The paper's (and today's only) algorithm is DDPG (``uarl.ddpg``: stable-baselines3's DDPG with an
optional critic warm-up and pre-tanh penalty). An algorithm's behaviour version is the component
``algo.<name>`` of ``uarl.behaviour``.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import import_module
from typing import Callable

DEFAULT = "ddpg"


def _ddpg(spec, venv, device):
    import numpy as np
    from stable_baselines3.common.noise import NormalActionNoise

    from uarl.ddpg import DDPG

    a = spec.study.ddpg
    n_actions = venv.action_space.shape[0]
    return DDPG(
        "MultiInputPolicy",
        venv,
        learning_rate=a.learning_rate,
        buffer_size=a.buffer_size,
        learning_starts=a.learning_starts,
        batch_size=a.batch_size,
        tau=a.tau,
        gamma=a.gamma,
        train_freq=1,
        gradient_steps=a.gradient_steps,
        action_noise=NormalActionNoise(np.zeros(n_actions), a.action_noise * np.ones(n_actions)),
        actor_warmup=a.actor_warmup,
        preact_l2=a.preact_l2,
        policy_kwargs=({"net_arch": list(a.net_arch), "features_extractor_kwargs": {"cnn_output_dim": a.cnn_features},
                        "share_features_extractor": a.share_features_extractor} if a.encoder == "cnn"
                       else {"net_arch": list(a.net_arch)}),
        seed=spec.seed,
        device=device,
        verbose=0,
    )


@dataclass(frozen=True)
class Algorithm:
    name: str
    cls_path: str
    """``module:Class`` of the stable-baselines3-style class (``.load(path, env=, device=)``)."""
    build: Callable
    """``build(spec, venv, device)``: a new agent for one run (``uarl.pipeline.RunSpec``)."""

    @property
    def component(self) -> str:
        return f"algo.{self.name}"

    def cls(self):
        module, name = self.cls_path.split(":")
        return getattr(import_module(module), name)

    def load(self, path, **kwargs):
        return self.cls().load(path, **kwargs)


ALGOS: dict[str, Algorithm] = {"ddpg": Algorithm("ddpg", "uarl.ddpg:DDPG", _ddpg)}


def get(name: str = DEFAULT) -> Algorithm:
    if name not in ALGOS:
        raise ValueError(f"algo={name!r} is not an algorithm; allowed: {sorted(ALGOS)}")
    return ALGOS[name]
