"""Expert demonstrations: collection, storage, balancing and a torch Dataset.

One artifact folder ``build/<profile>/data/demos-<key>/`` (see ``uarl.artifacts``):

* ``demos.npz``   ``images`` (uint8, N x 3 x H x W), ``steering``, ``throttle``, ``speed``
                  (float32), all collected samples in (map, episode, step) order;
* ``samples.csv`` one row per sample: map, episode, step, speed, throttle, steering,
                  lateral_offset;
* ``episodes.csv`` one row per expert episode (termination, distance, mean speed, ...);
* ``balanced.npz`` ``index``: the samples kept by the paper's balancing;
* ``manifest.json`` written last, with every file's hash.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm import tqdm

from uarl import artifacts
from uarl.scenario.sim import check_image_size, check_map, make_env

DEMOS, SAMPLES, EPISODES, BALANCED = "demos.npz", "samples.csv", "episodes.csv", "balanced.npz"


@dataclass(frozen=True)
class CollectConfig:
    """What the expert drives (built from the study: ``CollectConfig.of(study)``; no defaults here)."""

    maps: tuple[str, ...]
    """Maps to drive; every map named here is collected (the held-out one too)."""
    episodes_per_map: int
    image_size: int
    seed: int
    """Seeds every episode (through ``episode_seed``), so the data do not depend on workers."""
    env_kwargs: dict
    """Scenario parameters (duration, max_distance, traffic, obstacles, waypoint tolerance)."""
    workers: int = 1
    """Processes collecting in parallel (0: one per core); does not change the data."""

    def __post_init__(self) -> None:
        if not self.maps:
            raise ValueError("maps: give at least one map")
        for m in self.maps:
            check_map(m, "maps")
        check_image_size(self.image_size)
        if not isinstance(self.episodes_per_map, (int, np.integer)) or isinstance(self.episodes_per_map, bool) or self.episodes_per_map < 1:
            raise ValueError(f"episodes_per_map={self.episodes_per_map!r}: must be a positive integer")

    @classmethod
    def of(cls, study) -> "CollectConfig":
        return cls(maps=study.env.all_maps, episodes_per_map=study.data.episodes_per_map, image_size=study.env.image_size,
                   seed=study.seed, env_kwargs=study.env.env_kwargs(study.data.duration), workers=study.data.workers)


def is_straight(steering: np.ndarray, T_straight: float) -> np.ndarray:
    """|steering| <= T in the storage precision (float32), whatever the caller's dtype."""
    return np.abs(np.asarray(steering, dtype=np.float32)) <= np.float32(T_straight)


def episode_seed(seed: int, map_index: int, episode: int) -> int:
    return int(np.random.SeedSequence([seed, map_index, episode]).generate_state(1)[0])


def _drive_episode(job: tuple) -> dict:
    """One expert episode (runs in a worker process)."""
    from uarl.scenario.expert import IDMExpert, episode_summary

    map_name, map_index, episode, cfg = job
    env = make_env(map_name, cfg.image_size, **cfg.env_kwargs)
    expert = IDMExpert()
    seed = episode_seed(cfg.seed, map_index, episode)
    obs, info = env.reset(seed=seed)
    images, actions, speeds, laterals, infos = [], [], [], [], []
    done = False
    while not done:
        action = expert(env)
        images.append(obs["image"])
        speeds.append(float(obs["speed"][0]))
        laterals.append(info["lateral_offset"])
        actions.append(action)
        obs, _, terminated, truncated, info = env.step(action)
        infos.append(info)
        done = terminated or truncated
    env.close()
    actions = np.asarray(actions, dtype=np.float32)
    summary = {"map": map_name, "episode": episode, "seed": seed, **episode_summary(infos, speeds)}
    return {
        "images": np.asarray(images, dtype=np.uint8),
        "throttle": actions[:, 0],
        "steering": actions[:, 1],
        "speed": np.asarray(speeds, dtype=np.float32),
        "lateral": np.asarray(laterals, dtype=np.float32),
        "summary": summary,
    }


def simulate_in_parallel(fn, jobs: list, workers: int, desc: str, progress: bool = True) -> list:
    """``[fn(job) for job in jobs]`` over ``workers`` processes (0: one per core), in order
    (so the results do not depend on the worker count), with a progress bar.

    fork (Linux): workers inherit the imported modules and need no importable __main__;
    they only run the simulator, never torch. They die with their parent.
    """
    workers = workers or os.cpu_count() or 1
    bar = tqdm(total=len(jobs), desc=desc, unit="ep", disable=not progress)
    results = []
    if workers == 1:
        for job in jobs:
            results.append(fn(job))
            bar.update()
    else:
        method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
        with mp.get_context(method).Pool(workers, initializer=die_with_parent) as pool:
            for r in pool.imap(fn, jobs, chunksize=1):
                results.append(r)
                bar.update()
    bar.close()
    return results


@dataclass
class Demonstrations:
    images: np.ndarray
    steering: np.ndarray
    throttle: np.ndarray
    speed: np.ndarray
    samples: pd.DataFrame
    episodes: pd.DataFrame
    manifest: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.steering)


def collect(cfg: CollectConfig, progress: bool = True) -> Demonstrations:
    """Drive ``cfg.episodes_per_map`` expert episodes on every map; return all samples."""
    jobs = [(m, i, e, cfg) for i, m in enumerate(cfg.maps) for e in range(cfg.episodes_per_map)]
    results = simulate_in_parallel(_drive_episode, jobs, cfg.workers, "expert episodes", progress)
    samples = pd.concat(
        [
            pd.DataFrame(
                {
                    "map": r["summary"]["map"],
                    "episode": r["summary"]["episode"],
                    "step": np.arange(len(r["steering"])),
                    "speed": r["speed"],
                    "throttle": r["throttle"],
                    "steering": r["steering"],
                    "lateral_offset": r["lateral"],
                }
            )
            for r in results
        ],
        ignore_index=True,
    )
    return Demonstrations(
        images=np.concatenate([r["images"] for r in results]),
        steering=np.concatenate([r["steering"] for r in results]),
        throttle=np.concatenate([r["throttle"] for r in results]),
        speed=np.concatenate([r["speed"] for r in results]),
        samples=samples,
        episodes=pd.DataFrame([r["summary"] for r in results]),
    )


def save(demos: Demonstrations, directory: str | os.PathLike, kept: np.ndarray) -> None:
    """Write the demonstrations and the balanced index into ``directory`` (an artifact's staging folder)."""
    d = Path(directory)
    artifacts.save_npz(
        d / DEMOS, images=demos.images, steering=demos.steering, throttle=demos.throttle, speed=demos.speed
    )
    for name, df in ((SAMPLES, demos.samples), (EPISODES, demos.episodes)):
        with artifacts.atomic_path(d / name) as tmp:
            df.to_csv(tmp, index=False, float_format="%.6g")
    artifacts.save_npz(d / BALANCED, index=np.asarray(kept, dtype=np.int64))


def _load_npz(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path) as z:
            return {k: z[k] for k in z.files}
    except Exception as e:  # noqa: BLE001  (BadZipFile, EOFError, ValueError ...)
        raise artifacts.ArtifactError(f"{path}: cannot be read ({type(e).__name__}: {e}); delete its folder to rebuild") from None


def load(artifact: "artifacts.Artifact") -> Demonstrations:
    """The demonstrations of a verified dataset artifact (missing or corrupt: a clear error)."""
    man = artifact.manifest()  # raises, naming the folder, if missing, partial or corrupt
    d = artifact.dir
    arrays = _load_npz(d / DEMOS)
    return Demonstrations(**arrays, samples=pd.read_csv(d / SAMPLES), episodes=pd.read_csv(d / EPISODES), manifest=man)


def load_images(directory: str | os.PathLike) -> np.ndarray:
    """The camera images of a dataset artifact's folder (uint8, N x C x H x W), read without its tables."""
    return _load_npz(Path(directory) / DEMOS)["images"]


def load_balanced(artifact: "artifacts.Artifact") -> np.ndarray:
    artifact.manifest()
    return _load_npz(artifact.dir / BALANCED)["index"]


def balance(steering: np.ndarray, T_straight: float, p_straight: float, seed: int) -> np.ndarray:
    """Indices kept by the paper's balancing (sorted).

    Every sample with ``|steering| > T_straight`` is kept; each 'straight' sample
    (``|steering| <= T_straight``) is kept independently with probability ``p_straight``.
    """
    if not (0 <= T_straight < 1 and 0 <= p_straight <= 1):
        raise ValueError(f"T_straight={T_straight!r} must be in [0, 1), p_straight={p_straight!r} in [0, 1]")
    straight = is_straight(steering, T_straight)
    rng = np.random.default_rng(seed)
    keep = ~straight | (rng.random(len(steering)) < p_straight)
    return np.flatnonzero(keep)


def count_table(demos: Demonstrations, kept: np.ndarray, T_straight: float) -> pd.DataFrame:
    """Samples per map before and after balancing, and their straight fractions."""
    s = demos.samples.assign(kept=False)
    s.loc[kept, "kept"] = True
    s["straight"] = is_straight(demos.steering, T_straight)
    rows = {}
    for m, g in list(s.groupby("map", sort=True)) + [("all", s)]:
        k = g[g["kept"]]
        rows[m] = {
            "episodes": g.groupby(["map", "episode"]).ngroups,
            "samples": len(g),
            "straight_fraction": g["straight"].mean(),
            "kept": len(k),
            "kept_straight_fraction": k["straight"].mean() if len(k) else np.nan,
        }
    return pd.DataFrame(rows).T.astype({"episodes": int, "samples": int, "kept": int})


class SteeringDataset:
    """A torch ``Dataset`` of (image, steering) pairs over the stored arrays.

    Items are float32 images in [0, 1] (3 x H x W) and a steering tensor of shape (1,);
    ``batch(indices)`` gives a whole batch at once (what the training loop uses: one
    fancy-indexing copy instead of one per sample).
    """

    def __init__(self, images: np.ndarray, steering: np.ndarray, device: str = "cpu"):
        if len(images) != len(steering):
            raise ValueError(f"{len(images)} images but {len(steering)} steering values")
        self.images = images
        self.steering = np.asarray(steering, dtype=np.float32)
        self.device = device

    def __len__(self) -> int:
        return len(self.steering)

    def batch(self, indices: np.ndarray):
        import torch

        x = torch.from_numpy(self.images[indices]).to(self.device).float().div_(255.0)
        y = torch.from_numpy(self.steering[indices]).to(self.device)[:, None]
        return x, y

    def __getitem__(self, i: int):
        x, y = self.batch(np.array([i]))
        return x[0], y[0]


from uarl.plumbing import die_with_parent  # noqa: E402,F401 - process hygiene (uarl.plumbing)
