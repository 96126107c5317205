"""Common random numbers for paired runs (``run.common_random_numbers``).

Two runs of one seed and different conditions (``uncertainty_aware`` and ``constant``, say) start
alike -- same initial networks, same warm-up actions -- but without this their random streams part
as soon as their episodes end at different steps: an environment's next episode continues its
generator wherever the last one left it, and an estimator's dropout masks draw from the global torch
generator the algorithm also draws from (TD3's target smoothing, SAC's actions). The first study's
paired runs diverged by transition ~3,010 and their primary metrics correlated at +0.06.

With common random numbers every stream a run draws is a function of the run's seed and of *what*
is drawn, never of *when*:

- ``EpisodeSeeds``: the k-th episode of environment i is reset with the seed
  ``episode_seed(seed, i, k)`` -- its traffic, start and parked cars are the same in every run of
  that seed, whichever step it starts at (logged as ``episode_seed`` in ``episodes.csv``);
- ``StreamNoise``: the exploration noise of the t-th action comes from a generator of its own,
  seeded by the run's seed alone (it is saved with the model, so a resumed run continues it);
- ``PrivateTorchStream``: an estimator's forward (MC-dropout masks) draws from a torch generator
  of its own, so the algorithm's torch stream is the same with and without an estimator.

The replay buffer's minibatch indices (stable-baselines3 draws them from the global numpy generator,
which nothing else draws from then) are then the same in paired runs too.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

_ENV_TAG, _NOISE_TAG, _TORCH_TAG = 0xE5, 0x5E, 0x70


def episode_seed(seed: int, env_index: int, episode: int) -> int:
    """The reset seed of the ``episode``-th episode of environment ``env_index`` in a run of ``seed``."""
    return int(np.random.SeedSequence([int(seed), _ENV_TAG, int(env_index), int(episode)]).generate_state(1)[0])


class EpisodeSeeds(gym.Wrapper):
    """Resets the k-th episode of this environment with ``episode_seed(seed, env_index, k)``,
    whatever seed the caller passes (stable-baselines3 passes one at the first reset, none after).
    ``info["episode_seed"]`` on every reset and step names the episode's seed."""

    RESUME_STATE = ("episodes", "current")
    """What a checkpoint keeps (``uarl.rl.resume``)."""

    def __init__(self, env, seed: int, env_index: int, start: int = 0):
        super().__init__(env)
        if start < 0:
            raise ValueError(f"start={start!r}: the index of the next episode, >= 0")
        self.seed_, self.env_index, self.episodes = int(seed), int(env_index), int(start)
        self.current: int | None = None

    def reset(self, *, seed=None, options=None):
        self.current = episode_seed(self.seed_, self.env_index, self.episodes)
        self.episodes += 1
        obs, info = self.env.reset(seed=self.current, options=options)
        info["episode_seed"] = self.current
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["episode_seed"] = self.current
        return obs, reward, terminated, truncated, info


def _noise_base():
    from stable_baselines3.common.noise import ActionNoise

    return ActionNoise


class StreamNoise(_noise_base()):
    """Gaussian exploration noise N(0, sigma^2) per action dimension, from a generator seeded by the
    run's seed alone (one draw per vector step, added to every environment's action, as
    stable-baselines3's ``NormalActionNoise`` is)."""

    def __init__(self, seed: int, sigma: np.ndarray):
        super().__init__()
        self.seed_, self.sigma = int(seed), np.asarray(sigma, dtype=np.float64)
        self.reset()

    def reset(self) -> None:
        # an episode's end resets noise processes in stable-baselines3; a white-noise stream goes on
        if not hasattr(self, "rng"):
            self.rng = np.random.default_rng([self.seed_, _NOISE_TAG])

    def __call__(self) -> np.ndarray:
        return self.rng.normal(0.0, self.sigma)

    def __repr__(self) -> str:
        return f"StreamNoise(seed={self.seed_}, sigma={self.sigma})"


class PrivateTorchStream:
    """A torch random stream of its own: ``with stream:`` swaps it in for the global generators
    (CPU, and CUDA where used) and swaps the global ones back after."""

    def __init__(self, seed: int, cuda: bool = False):
        import torch

        with torch.random.fork_rng(devices=[torch.cuda.current_device()] if cuda else []):
            torch.manual_seed(int(np.random.SeedSequence([int(seed), _TORCH_TAG]).generate_state(1)[0]))
            self._cpu = torch.get_rng_state()
            self._cuda = torch.cuda.get_rng_state() if cuda else None
        self.cuda = cuda
        self._saved = None

    def __enter__(self):
        import torch

        self._saved = (torch.get_rng_state(), torch.cuda.get_rng_state() if self.cuda else None)
        torch.set_rng_state(self._cpu)
        if self.cuda:
            torch.cuda.set_rng_state(self._cuda)
        return self

    def __exit__(self, *exc):
        import torch

        self._cpu = torch.get_rng_state()
        torch.set_rng_state(self._saved[0])
        if self.cuda:
            self._cuda = torch.cuda.get_rng_state()
            torch.cuda.set_rng_state(self._saved[1])
        self._saved = None
        return False


class Private:
    """``estimator`` whose every call runs in a ``PrivateTorchStream`` of ``seed``."""

    def __init__(self, estimator, seed: int, cuda: bool = False):
        self.inner, self.stream = estimator, PrivateTorchStream(seed, cuda)

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def __call__(self, *args, **kwargs):
        with self.stream:
            return self.inner(*args, **kwargs)


def private(estimator, seed: int, cuda: bool = False):
    """``estimator`` in a private torch stream (``Private``); None stays None."""
    return None if estimator is None else Private(estimator, seed, cuda)


def counters(venv) -> list[int] | None:
    """The next episode index of every environment of a vector env built with ``EpisodeSeeds``
    (None without): what a checkpoint keeps so that a resumed run draws fresh episode seeds."""
    envs = getattr(_base(venv), "envs", None)
    if not envs or not isinstance(envs[0], EpisodeSeeds):
        return None
    return [e.episodes for e in envs]


def _base(venv):
    while hasattr(venv, "venv"):
        venv = venv.venv
    return venv

