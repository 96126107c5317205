"""Noise-injected expert rollouts for the perception network (DART, Laskey et al. 2017).

The IDM/MOBIL expert drives; every step, the action *applied* is its command plus an AR(1)
noise (``rho``, stationary sd ``sigma`` in action units, independently on throttle and
steering), so the car drifts off the lane centre, turns at odd headings and runs at other
speeds, and the expert's corrections bring it back. Each frame is labelled by the simulator
(``uarl.scenario.affordances``) and with the expert's command in that state. Episode ``e`` of
map ``m`` drives with sigma ``noise[e % len(noise)]`` from ``episode_seed(seed, m, e)``: the data
do not depend on the worker count.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uarl.scenario import affordances as A
from uarl.scenario.data import episode_seed, simulate_in_parallel

SALT = 0x9E2C
"""Separates these rollouts' seeds from the demonstrations' (same study seed, other episodes)."""


@dataclass(frozen=True)
class Rollouts:
    """Where and how the noisy expert drives (``Rollouts.of(study)``)."""

    maps: tuple[str, ...]
    episodes_per_map: tuple[int, ...]
    """Episodes on each map of ``maps`` (the held-out map: evaluation only)."""
    noise: tuple[float, ...]
    rho: float
    image_size: int
    seed: int
    env_kwargs: dict
    workers: int = 0
    affordances: str = A.DEFAULT_SET
    """The affordance set that labels every frame (``uarl.scenario.affordances.SETS``)."""

    @classmethod
    def of(cls, study) -> "Rollouts":
        p = study.perception
        maps = tuple(study.env.train_maps) + (study.env.heldout_map,)
        return cls(maps=maps, episodes_per_map=(p.episodes_per_map,) * len(study.env.train_maps) + (p.heldout_episodes,),
                   noise=tuple(p.noise), rho=p.rho, image_size=study.env.image_size, seed=study.seed,
                   env_kwargs=study.env.env_kwargs(p.duration), workers=p.workers, affordances=p.affordances)

    def jobs(self) -> list[tuple]:
        return [(m, i, e, self) for i, (m, n) in enumerate(zip(self.maps, self.episodes_per_map)) for e in range(n)]


def drive(job: tuple) -> dict:
    """One noisy expert episode (a worker process): per step the frame, speed, labels, command."""
    from uarl.scenario.expert import IDMExpert
    from uarl.scenario.sim import make_env

    map_name, map_index, episode, cfg = job
    sigma = float(cfg.noise[episode % len(cfg.noise)])
    seed = episode_seed(cfg.seed ^ SALT, map_index, episode)
    rng = np.random.default_rng(seed)
    env = make_env(map_name, cfg.image_size, **cfg.env_kwargs)
    expert = IDMExpert()
    label = A.get(cfg.affordances)
    obs, info = env.reset(seed=seed)
    images, speeds, labels, commands = [], [], [], []
    noise = np.zeros(2)
    innovation = sigma * np.sqrt(1.0 - cfg.rho ** 2)
    done = False
    while not done:
        command = expert(env)
        images.append(obs["image"])
        speeds.append(float(obs["speed"][0]))
        labels.append(label(env))
        commands.append(command)
        noise = cfg.rho * noise + innovation * rng.standard_normal(2)
        obs, _, terminated, truncated, info = env.step(np.clip(command + noise, -1.0, 1.0))
        done = terminated or truncated
    env.close()
    n = len(images)
    return {"images": np.asarray(images, dtype=np.uint8), "speed": np.asarray(speeds, dtype=np.float32),
            "labels": np.asarray(labels, dtype=np.float32), "command": np.asarray(commands, dtype=np.float32),
            "map": np.array([map_name] * n), "episode": np.full(n, episode, dtype=np.int32),
            "sigma": np.full(n, sigma, dtype=np.float32),
            "summary": {"map": map_name, "episode": episode, "seed": seed, "sigma": sigma, "steps": n,
                        "termination": info["termination"], "distance": info["distance"]}}


def collect(cfg: Rollouts, progress: bool = True) -> tuple[dict, list[dict]]:
    """Every episode of ``cfg``, concatenated in (map, episode, step) order, and one summary per episode."""
    eps = simulate_in_parallel(drive, cfg.jobs(), cfg.workers, "noisy expert rollouts", progress)
    keys = ("images", "speed", "labels", "command", "map", "episode", "sigma")
    return {k: np.concatenate([e[k] for e in eps]) for k in keys}, [e["summary"] for e in eps]
