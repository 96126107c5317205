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


def ar1_step(prev, e: np.ndarray, sigma: np.ndarray, rho: float) -> np.ndarray:
    """One step of the AR(1) exploration noise with stationary sd ``sigma`` from standard normal draws ``e``: the
    run's first (``prev`` None) from the stationary law."""
    return sigma * e if prev is None else rho * prev + np.sqrt(1.0 - rho ** 2) * sigma * e


class CorrelatedNoise(_noise_base()):
    """The AR(1) exploration noise (``algo.noise_correlation``) drawn from numpy's global generator, as
    stable-baselines3's ``NormalActionNoise`` is (the runs without common random numbers). A continuing process:
    stable-baselines3 resets noise at an episode's end and at every call of learn, i.e. at every checkpoint of a
    run (``uarl.rl.train.RunState.learn``), so a reset that restarted it would make the logs depend on where the
    checkpoints fall; it goes on instead (its law is stationary, so an episode's first draw is as any other)."""

    def __init__(self, sigma: np.ndarray, rho: float):
        super().__init__()
        self.sigma, self.rho = np.asarray(sigma, dtype=np.float64), float(rho)
        if not 0.0 < self.rho < 1.0:
            raise ValueError(f"noise_correlation={rho!r}: must be in (0, 1)")
        self.prev = None

    def reset(self) -> None:
        pass

    def __call__(self) -> np.ndarray:
        self.prev = ar1_step(self.prev, np.random.normal(size=self.sigma.shape), self.sigma, self.rho)
        return self.prev

    def __repr__(self) -> str:
        return f"CorrelatedNoise(sigma={self.sigma}, rho={self.rho})"


class StreamNoise(_noise_base()):
    """Gaussian exploration noise N(0, sigma^2) per action dimension, from a generator seeded by the
    run's seed alone (one draw per vector step, added to every environment's action, as
    stable-baselines3's ``NormalActionNoise`` is). ``rho`` > 0: an AR(1) process of that correlation from one
    draw to the next, ``n_t = rho n_(t-1) + sqrt(1 - rho^2) sigma e_t`` (stationary sd ``sigma``, a continuing
    process as ``CorrelatedNoise``; its state travels with the model's checkpoint); 0: white noise, drawn exactly
    as before the option existed."""

    def __init__(self, seed: int, sigma: np.ndarray, rho: float = 0.0):
        super().__init__()
        self.seed_, self.sigma, self.rho = int(seed), np.asarray(sigma, dtype=np.float64), float(rho)
        if not 0.0 <= self.rho < 1.0:
            raise ValueError(f"noise_correlation={rho!r}: must be in [0, 1)")
        self.reset()

    def reset(self) -> None:
        # stable-baselines3 resets noise processes at an episode's end and at every call of learn (the segments
        # between checkpoints): the stream goes on, white or correlated (``CorrelatedNoise``)
        if not hasattr(self, "rng"):
            self.rng = np.random.default_rng([self.seed_, _NOISE_TAG])
            self.prev = None

    def __call__(self) -> np.ndarray:
        if getattr(self, "rho", 0.0) == 0.0:  # (a checkpoint pickled before the option: white)
            return self.rng.normal(0.0, self.sigma)
        self.prev = ar1_step(self.prev, self.rng.normal(0.0, 1.0, size=self.sigma.shape), self.sigma, self.rho)
        return self.prev

    def __repr__(self) -> str:
        return f"StreamNoise(seed={self.seed_}, sigma={self.sigma}, rho={self.rho})"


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

