"""Expert demonstrations: collection, storage, balancing and a torch Dataset.

Layout under ``build/<profile>/data/``:

* ``demos.npz``   ``images`` (uint8, N x 3 x H x W), ``steering``, ``throttle``, ``speed``
                  (float32), all collected samples in (map, episode, step) order;
* ``samples.csv`` one row per sample: map, episode, step, speed, throttle, steering,
                  lateral_offset;
* ``episodes.csv`` one row per expert episode (termination, distance, mean speed, ...);
* ``demos.json``  the collection manifest;
* ``balanced.npz`` ``index``: the samples kept by the paper's balancing, with
                  ``balanced.json`` its manifest.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm import tqdm

from uarl import artifacts
from uarl.sim import DEFAULT_MAPS, check_image_size, check_map, make_env

DEMOS, SAMPLES, EPISODES, DEMOS_MANIFEST = "demos.npz", "samples.csv", "episodes.csv", "demos.json"
BALANCED, BALANCED_MANIFEST = "balanced.npz", "balanced.json"


@dataclass
class CollectConfig:
    """What the expert drives and how much of it is recorded."""

    maps: tuple[str, ...] = DEFAULT_MAPS
    """Maps to drive; every map named here is collected (the held-out one too)."""
    episodes_per_map: int = 40
    """Expert episodes per map."""
    image_size: int = 64
    """Camera side in pixels (>= 32)."""
    seed: int = 0
    """Seeds every episode (through ``episode_seed``), so the data do not depend on workers."""
    duration: float = 40.0
    """Episode time limit in seconds."""
    max_distance: float = 300.0
    """Episode distance limit in metres along the road."""
    other_vehicles: int = 4
    """IDM/MOBIL vehicles besides the ego."""
    obstacles: int = 3
    """Parked cars standing in a lane."""
    workers: int = 1
    """Processes collecting in parallel (0: one per core)."""

    def __post_init__(self) -> None:
        self.maps = tuple(self.maps)
        if not self.maps:
            raise ValueError("maps: give at least one map")
        for m in self.maps:
            check_map(m, "maps")
        if len(set(self.maps)) != len(self.maps):
            raise ValueError(f"maps={list(self.maps)}: each map once")
        if not isinstance(self.episodes_per_map, (int, np.integer)) or self.episodes_per_map <= 0:
            raise ValueError(f"episodes_per_map={self.episodes_per_map!r}: must be a positive integer")
        check_image_size(self.image_size)
        if self.duration <= 0 or self.max_distance <= 0:
            raise ValueError(f"duration={self.duration}, max_distance={self.max_distance}: must be > 0")
        if self.other_vehicles < 0 or self.obstacles < 0:
            raise ValueError(f"other_vehicles={self.other_vehicles}, obstacles={self.obstacles}: must be >= 0")
        if self.workers < 0:
            raise ValueError(f"workers={self.workers}: must be >= 0 (0 = one per core)")

    def env_config(self) -> dict:
        return {
            "duration": self.duration,
            "max_distance": self.max_distance,
            "other_vehicles": self.other_vehicles,
            "obstacles": self.obstacles,
        }

    def identity(self) -> dict:
        """The parameters that determine the data (``workers`` does not)."""
        d = asdict(self)
        d.pop("workers")
        d["maps"] = list(self.maps)
        return d


@dataclass
class BalanceConfig:
    """The paper's balancing: keep every |steer| > T; keep a 'straight' sample with prob. p."""

    T_straight: float = 0.05
    p_straight: float = 0.4
    seed: int = 0

    def __post_init__(self) -> None:
        if not (0.0 <= self.T_straight < 1.0):
            raise ValueError(f"T_straight={self.T_straight!r}: must be in [0, 1)")
        if not (0.0 <= self.p_straight <= 1.0):
            raise ValueError(f"p_straight={self.p_straight!r}: must be in [0, 1]")


def episode_seed(seed: int, map_index: int, episode: int) -> int:
    return int(np.random.SeedSequence([seed, map_index, episode]).generate_state(1)[0])


def _drive_episode(job: tuple) -> dict:
    """One expert episode (runs in a worker process)."""
    from uarl.expert import IDMExpert, episode_summary

    map_name, map_index, episode, cfg_dict = job
    cfg = CollectConfig(**cfg_dict)
    env = make_env(map_name, cfg.image_size, **cfg.env_config())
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
    jobs = [(m, i, e, asdict(cfg)) for i, m in enumerate(cfg.maps) for e in range(cfg.episodes_per_map)]
    workers = cfg.workers or os.cpu_count() or 1
    bar = tqdm(total=len(jobs), desc="expert episodes", unit="ep", disable=not progress)
    results = []
    if workers == 1:
        for job in jobs:
            results.append(_drive_episode(job))
            bar.update()
    else:
        # fork (Linux): workers inherit the imported modules and need no importable __main__;
        # they only run the simulator, never torch.
        method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
        with mp.get_context(method).Pool(workers) as pool:
            for r in pool.imap(_drive_episode, jobs, chunksize=1):  # ordered: same data for any workers
                results.append(r)
                bar.update()
    bar.close()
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


def save(demos: Demonstrations, directory: str | os.PathLike, cfg: CollectConfig) -> dict:
    """Write the demonstrations atomically; the manifest goes last (it marks completion)."""
    d = Path(directory)
    artifacts.save_npz(
        d / DEMOS, images=demos.images, steering=demos.steering, throttle=demos.throttle, speed=demos.speed
    )
    for name, df in ((SAMPLES, demos.samples), (EPISODES, demos.episodes)):
        with artifacts.atomic_path(d / name) as tmp:
            df.to_csv(tmp, index=False, float_format="%.6g")
    man = artifacts.manifest("demonstrations", cfg.identity(), cfg.seed, samples=len(demos), files=[DEMOS, SAMPLES, EPISODES])
    artifacts.write_json(d / DEMOS_MANIFEST, man)
    demos.manifest = man
    return man


def load(directory: str | os.PathLike) -> Demonstrations:
    d = Path(directory)
    missing = [n for n in (DEMOS_MANIFEST, DEMOS, SAMPLES, EPISODES) if not (d / n).exists()]
    if missing:
        raise FileNotFoundError(
            f"no complete dataset in {d} (missing {', '.join(missing)}): run notebooks/01_data first "
            "(make smoke or make paper), or set reuse=False to collect"
        )
    with np.load(d / DEMOS) as z:
        arrays = {k: z[k] for k in z.files}
    return Demonstrations(
        **arrays,
        samples=pd.read_csv(d / SAMPLES),
        episodes=pd.read_csv(d / EPISODES),
        manifest=artifacts.read_json(d / DEMOS_MANIFEST),
    )


def collect_or_load(cfg: CollectConfig, directory: str | os.PathLike, reuse: bool = True, progress: bool = True) -> Demonstrations:
    """Reuse the dataset in ``directory`` if its manifest records the same parameters."""
    d = Path(directory)
    if reuse and artifacts.same_params(d / DEMOS_MANIFEST, cfg.identity()):
        return load(d)
    demos = collect(cfg, progress=progress)
    save(demos, d, cfg)
    return demos


def balance(steering: np.ndarray, cfg: BalanceConfig) -> np.ndarray:
    """Indices kept by the paper's balancing (sorted).

    Every sample with ``|steering| > T_straight`` is kept; each 'straight' sample
    (``|steering| <= T_straight``) is kept independently with probability ``p_straight``.
    """
    steering = np.asarray(steering)
    straight = np.abs(steering) <= cfg.T_straight
    rng = np.random.default_rng(cfg.seed)
    keep = ~straight | (rng.random(len(steering)) < cfg.p_straight)
    return np.flatnonzero(keep)


def save_balanced(index: np.ndarray, directory: str | os.PathLike, cfg: BalanceConfig, demos_manifest: dict) -> None:
    d = Path(directory)
    artifacts.save_npz(d / BALANCED, index=np.asarray(index, dtype=np.int64))
    artifacts.write_json(
        d / BALANCED_MANIFEST,
        artifacts.manifest("balanced", asdict(cfg), cfg.seed, kept=int(len(index)), demos=demos_manifest.get("params")),
    )


def load_balanced(directory: str | os.PathLike) -> np.ndarray:
    d = Path(directory)
    if not (d / BALANCED_MANIFEST).exists():
        raise FileNotFoundError(f"no balanced index in {d}: run notebooks/01_data first")
    with np.load(d / BALANCED) as z:
        return z["index"]


def count_table(demos: Demonstrations, kept: np.ndarray, T_straight: float) -> pd.DataFrame:
    """Samples per map before and after balancing, and their straight fractions."""
    s = demos.samples.assign(kept=False)
    s.loc[kept, "kept"] = True
    s["straight"] = s["steering"].abs() <= T_straight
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


def check_heldout(maps, heldout_map: str) -> str:
    """The held-out (evaluation) map must be one of the collected maps, with others to train on."""
    maps = list(maps)
    if heldout_map not in maps:
        raise ValueError(f"heldout_map={heldout_map!r}: must be one of the collected maps {maps}")
    if len(maps) < 2:
        raise ValueError(f"maps={maps}: need at least one training map besides heldout_map={heldout_map!r}")
    return heldout_map
