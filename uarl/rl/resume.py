"""Exact resumes: a run killed and started again writes the same logs as one never interrupted.

A checkpoint (``uarl.rl.train.run``, every ``run.checkpoint_every`` transitions, between two calls of
the algorithm's ``learn``, so that the last transition is stored and its update done) keeps, besides
the model and its replay buffer:

* every random stream the run draws from: numpy's global generator (the replay minibatches), torch's
  (SAC's actions, TD3's smoothing), Python's, the action space's (the warm-up's random actions), the
  estimator's private torch stream and its own generator where it has one;
* every environment's episode in flight, as the seed and generator state it was reset with and the
  actions applied since (``Replayable``): the simulator is deterministic given those, so a resume
  resets each environment the same way and re-applies the actions, and stands where the run stood
  (no episode is abandoned, none starts early: the sequence of episode seeds is the uninterrupted one);
* the state of the vector wrappers (the risk schedule's clocks and held values, the previous action)
  and of the run logger's episodes in flight.

``capture`` collects that into one picklable dict, ``restore`` puts it back after the model is loaded
(loading reseeds the global generators and the action space: restore must come after it).
"""

from __future__ import annotations

import copy
import random

import gymnasium as gym
import numpy as np

LOGGER_STATE = ("acc", "_open", "frames", "_window")
"""What the run logger holds of the episodes in flight (the finished ones are in its files)."""


def _generator_state(g) -> dict | None:
    return None if g is None else dict(g.bit_generator.state)


def _generator(state: dict) -> np.random.Generator:
    bg = getattr(np.random, state["bit_generator"])()
    bg.state = state
    return np.random.Generator(bg)


class Replayable(gym.Wrapper):
    """Records how the current episode of one environment came about: the seed and generator state of its
    reset and every action since, so that ``replay`` can bring a fresh environment to the same state."""

    def __init__(self, env) -> None:
        super().__init__(env)
        self.episode: dict = {"seed": None, "rng": None, "options": None, "actions": []}

    def reset(self, *, seed=None, options=None):
        self.episode = {"seed": seed, "rng": _generator_state(getattr(self.env.unwrapped, "_np_random", None)),
                        "options": options, "actions": []}
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        self.episode["actions"].append(np.array(action, copy=True))
        return self.env.step(action)

    def replay(self, episode: dict) -> None:
        """Reset as the recorded episode was reset and apply its actions (its rollouts' outputs are dropped)."""
        if episode["seed"] is None and episode["rng"] is None:
            raise ValueError("an episode reset without a seed from an unseeded generator cannot be replayed")
        if episode["rng"] is not None:
            self.env.unwrapped._np_random = _generator(episode["rng"])
        self.env.reset(seed=episode["seed"], options=episode["options"])
        for a in episode["actions"]:
            self.env.step(a)
        self.episode = {**episode, "actions": [np.array(a, copy=True) for a in episode["actions"]]}


def _layers(env):
    while True:
        yield env
        if not hasattr(env, "env"):
            return
        env = env.env


def _vec_layers(venv):
    while True:
        yield venv
        if not hasattr(venv, "venv"):
            return
        venv = venv.venv


def _stateful(obj) -> dict:
    """An object's declared resume state (``RESUME_STATE``: attribute names), copied."""
    return {k: copy.deepcopy(getattr(obj, k)) for k in getattr(type(obj), "RESUME_STATE", ())}


def _estimator_state(estimator) -> dict:
    out = {}
    stream = getattr(estimator, "stream", None)  # uarl.rl.crn.Private
    if stream is not None:
        out["stream"] = (stream._cpu.clone(), None if stream._cuda is None else stream._cuda.clone())
    inner = getattr(estimator, "inner", estimator)
    if isinstance(getattr(inner, "rng", None), np.random.Generator):
        out["rng"] = _generator_state(inner.rng)
    return out


def capture(model, venv, estimator, logger) -> dict:
    """Everything a resume needs beyond the model and the replay buffer (see the module's docstring)."""
    import torch

    base = list(_vec_layers(venv))[-1]
    envs = []
    for e in base.envs:
        layers = list(_layers(e))
        rep = next(x for x in layers if isinstance(x, Replayable))
        envs.append({"episode": rep.episode, "layers": [_stateful(x) for x in layers]})
    return {
        "numpy": np.random.get_state(), "python": random.getstate(), "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None,
        "action_space": _generator_state(getattr(model.action_space, "_np_random", None)),
        "demonstrations": _generator_state(getattr(model, "demo_rng", None)),
        "estimator": _estimator_state(estimator) if estimator is not None else {},
        "envs": envs, "vec": [_stateful(w) for w in _vec_layers(venv)],
        "logger": {k: getattr(logger, k) for k in LOGGER_STATE},
    }


def restore(state: dict, model, venv, estimator, logger) -> None:
    """Put a ``capture`` back: the environments replayed to where they stood, then every wrapper's and the
    logger's state, then the random streams (last: replaying and loading draw from some of them)."""
    import torch

    layers = list(_vec_layers(venv))
    base = layers[-1]
    for e, saved in zip(base.envs, state["envs"]):
        env_layers = list(_layers(e))
        next(x for x in env_layers if isinstance(x, Replayable)).replay(saved["episode"])
        for x, s in zip(env_layers, saved["layers"]):
            for k, v in s.items():
                setattr(x, k, v)
    if hasattr(base, "_seeds"):  # loading the model seeded the vector env's next resets: not the run's own
        base._seeds = [None] * base.num_envs
    for w, s in zip(layers, state["vec"]):
        for k, v in s.items():
            setattr(w, k, v)
    for k, v in state["logger"].items():
        setattr(logger, k, v)
    est = state["estimator"]
    if est.get("stream") is not None:
        estimator.stream._cpu, estimator.stream._cuda = est["stream"]
    if est.get("rng") is not None:
        getattr(estimator, "inner", estimator).rng = _generator(est["rng"])
    if state.get("demonstrations") is not None:  # the batches' demonstration rows (uarl.rl.ddpg)
        model.demo_rng = _generator(state["demonstrations"])
    if state["action_space"] is not None:
        model.action_space._np_random = _generator(state["action_space"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])
    torch.set_rng_state(state["torch"])
    if state["cuda"] is not None and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
