"""The RL agent's view of the camera: the frozen IL network's features (``ddpg.encoder: il_features``).

With ``encoder: cnn`` (the reference, the paper's end-to-end layout) stable-baselines3's
CNN reads the 3 x 64 x 64 image and is trained by the DDPG losses: every gradient step
runs three CNNs forward and two backward on a batch of 128 images, ~88% of a transition's
CPU time. With ``encoder: il_features`` the image is mapped once per environment step to
the imitation network's pooled last-stage activations (member 0 of 02_imitation, eval
mode, dropout off: a deterministic 8 x width vector, 256 numbers at width 32), and actor
and critic are MLPs on (features, speed). The IL network already learned, from the expert's
demonstrations, which image content matters for steering; the DDPG update then has no CNN
at all and the replay buffer stores 1 KiB per state instead of 12 KiB.

The features are what ``model.head`` reads: ``avgpool(body(stem(x)))`` with every dropout
layer inactive. Baseline and uncertainty-aware runs use the same frozen encoder, so the
conditions still differ only in their reward.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnvWrapper

from uarl.imitation.features import ILFeatures  # noqa: F401 - the IL network's features, re-exported (uarl.imitation.features)
from uarl.scenario.affordances import NAMES, affordances, get

FEATURES = "features"


def feature_space(dim: int) -> gym.spaces.Box:
    return gym.spaces.Box(low=0.0, high=np.inf, shape=(dim,), dtype=np.float32)


def to_features(obs: dict, encoder: ILFeatures) -> dict:
    """One observation dict (batched or not) with its image replaced by the features."""
    image = obs["image"]
    single = image.ndim == 3
    f = encoder(image[None] if single else image)
    out = {k: v for k, v in obs.items() if k != "image"}
    out[FEATURES] = f[0] if single else f
    return out


class FrameReadout(VecEnvWrapper):
    """A VecEnv whose camera frame is replaced, in every observation, by what ``read`` makes of it: the frames
    of one step (a finished episode's terminal frame included: it is the next state of the last transition in
    the replay buffer) in one call. The frame stays available as ``info["camera"]`` (the terminal one for a
    finished episode), for recordings. A subclass names the observation keys ``read`` takes (``READS``) and
    gives ``read(stacked) -> values`` and ``view(obs, values) -> observation``."""

    READS: tuple[str, ...] = ("image",)

    def read(self, stacked: dict) -> np.ndarray:
        raise NotImplementedError

    def view(self, obs: dict, values) -> dict:
        raise NotImplementedError

    def reset(self):
        obs = self.venv.reset()
        return self.view(obs, self.read({k: obs[k] for k in self.READS}))

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        n = len(obs["image"])
        terminal = [i for i, (d, info) in enumerate(zip(dones, infos)) if d and "terminal_observation" in info]
        terms = [infos[i]["terminal_observation"] for i in terminal]
        stacked = {k: np.concatenate([obs[k]] + [np.asarray(t[k])[None] for t in terms]) for k in self.READS}
        values = self.read(stacked)  # every frame of this step in one call
        out = self.view(obs, values[:n])
        for j, i in enumerate(terminal):
            infos[i]["camera"] = terms[j]["image"]
            infos[i]["terminal_observation"] = self.view(terms[j], values[n + j])
        for i, info in enumerate(infos):
            info.setdefault("camera", obs["image"][i])
        return out, rewards, dones, infos


class FeatureObservation(FrameReadout):
    """A VecEnv of ``uarl/Town-v0`` seen through the frozen IL encoder: observations become
    ``{"features": (n, dim), "speed": (n, 1)}`` (``FrameReadout``)."""

    def __init__(self, venv, encoder: ILFeatures) -> None:
        spaces = dict(venv.observation_space.spaces)
        del spaces["image"]
        spaces[FEATURES] = feature_space(encoder.dim)
        super().__init__(venv, observation_space=gym.spaces.Dict(spaces))
        self.encoder = encoder

    def read(self, stacked: dict) -> np.ndarray:
        return self.encoder(stacked["image"])

    def view(self, obs: dict, values) -> dict:
        out = {k: v for k, v in obs.items() if k != "image"}
        out[FEATURES] = values
        return out


PREVIOUS_ACTION = "prev_action"


class PreviousAction(VecEnvWrapper):
    """Adds the agent's own previous action to its observation (``algo.previous_action``):
    ``prev_action`` (n, 2) in [-1, 1], zeros at the start of an episode; a finished episode's
    ``terminal_observation`` carries the action that ended it. What the agent did, nothing the
    camera does not show is added."""

    RESUME_STATE = ("_prev", "_last")

    def __init__(self, venv) -> None:
        spaces = dict(venv.observation_space.spaces)
        spaces[PREVIOUS_ACTION] = gym.spaces.Box(low=-1.0, high=1.0, shape=(2,), dtype=np.float32)
        super().__init__(venv, observation_space=gym.spaces.Dict(spaces))
        self._prev = np.zeros((venv.num_envs, 2), dtype=np.float32)
        self._last = self._prev.copy()

    def reset(self):
        obs = self.venv.reset()
        self._prev[:] = 0.0
        return {**obs, PREVIOUS_ACTION: self._prev.copy()}

    def step_async(self, actions) -> None:
        self._last = np.clip(np.asarray(actions, dtype=np.float32).reshape(self.num_envs, 2), -1.0, 1.0)
        self.venv.step_async(actions)

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        for i, done in enumerate(dones):
            if done and "terminal_observation" in infos[i]:
                infos[i]["terminal_observation"] = {**infos[i]["terminal_observation"], PREVIOUS_ACTION: self._last[i].copy()}
        self._prev = np.where(np.asarray(dones, dtype=bool)[:, None], 0.0, self._last).astype(np.float32)
        return {**obs, PREVIOUS_ACTION: self._prev.copy()}, rewards, dones, infos


AFFORDANCES = "affordances"


def affordance_space(dim: int = len(NAMES)):
    return gym.spaces.Box(low=-np.inf, high=np.inf, shape=(int(dim),), dtype=np.float32)


class SimulatorAffordances(gym.ObservationWrapper):
    """One env's observation plus the simulator's affordances (``uarl.scenario.affordances``): the
    privileged reference (``algo.encoder: privileged``) reads them; no other encoder is given them."""

    def __init__(self, env, kind: str = "ego") -> None:
        """``kind``: the affordance set (``uarl.scenario.affordances.SETS``; ``perception.affordances``)."""
        super().__init__(env)
        self.label = get(kind)
        self.observation_space = gym.spaces.Dict({**env.observation_space.spaces,
                                                  AFFORDANCES: affordance_space(len(self.label))})

    def observation(self, obs):
        return {**obs, AFFORDANCES: self.label(self.env)}


class AffordanceObservation(FrameReadout):
    """A VecEnv of ``uarl/Town-v0`` seen as affordances + speed (``FrameReadout``).

    ``encoder`` given (``algo.encoder: perception``): the perception network reads them from each
    frame and the speed (``uarl.perception.model.PerceptionEncoder``); the observation is a function of
    the frame and the speed only. ``encoder`` None (``privileged``): the simulator's values, which the
    envs' ``SimulatorAffordances`` put in the observation. Observations become ``{"affordances": (n, 23),
    "speed": (n, 1)}``."""

    def __init__(self, venv, encoder=None) -> None:
        spaces = {k: v for k, v in venv.observation_space.spaces.items() if k not in ("image", AFFORDANCES)}
        dim = encoder.dim if encoder is not None else venv.observation_space.spaces[AFFORDANCES].shape[0] \
            if AFFORDANCES in venv.observation_space.spaces else len(NAMES)
        spaces[AFFORDANCES] = affordance_space(dim)
        super().__init__(venv, observation_space=gym.spaces.Dict(spaces))
        self.encoder = encoder
        if encoder is None and AFFORDANCES not in venv.observation_space.spaces:
            raise ValueError("the privileged observation needs the envs wrapped in SimulatorAffordances")
        self.READS = ("image", "speed") if encoder is not None else ("image", AFFORDANCES)

    def read(self, stacked: dict) -> np.ndarray:
        return stacked[AFFORDANCES] if self.encoder is None else self.encoder(stacked["image"], stacked["speed"])

    def view(self, obs: dict, values) -> dict:
        out = {k: v for k, v in obs.items() if k not in ("image", AFFORDANCES)}
        out[AFFORDANCES] = np.asarray(values, dtype=np.float32)
        return out


class AffordanceHistory(VecEnvWrapper):
    """The last ``k`` affordance vectors in the observation (``algo.history``), oldest first, as one vector of
    ``k x 23``: how the road and the objects ahead change from step to step (closing speeds). At an episode's
    start its first vector stands in for the ones before; a finished episode's ``terminal_observation`` ends
    with its last vector."""

    RESUME_STATE = ("_hist",)

    def __init__(self, venv, k: int) -> None:
        dim = venv.observation_space.spaces[AFFORDANCES].shape[0]
        spaces = dict(venv.observation_space.spaces)
        spaces[AFFORDANCES] = gym.spaces.Box(low=-np.inf, high=np.inf, shape=(k * dim,), dtype=np.float32)
        super().__init__(venv, observation_space=gym.spaces.Dict(spaces))
        self.k = int(k)
        self._hist = np.zeros((venv.num_envs, self.k, dim), dtype=np.float32)

    def _out(self, obs, hist):
        return {**obs, AFFORDANCES: hist.reshape(len(hist), -1).copy()}

    def reset(self):
        obs = self.venv.reset()
        self._hist[:] = obs[AFFORDANCES][:, None, :]
        return self._out(obs, self._hist)

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        new = obs[AFFORDANCES]
        for i, done in enumerate(dones):
            if done and "terminal_observation" in infos[i]:
                term = infos[i]["terminal_observation"]
                last = np.concatenate([self._hist[i, 1:], term[AFFORDANCES][None]])
                infos[i]["terminal_observation"] = {**term, AFFORDANCES: last.reshape(-1).copy()}
        self._hist = np.concatenate([self._hist[:, 1:], new[:, None, :]], axis=1)
        for i, done in enumerate(dones):
            if done:  # a new episode: its first vector stands in for the ones before
                self._hist[i] = new[i][None, :]
        return self._out(obs, self._hist), rewards, dones, infos
