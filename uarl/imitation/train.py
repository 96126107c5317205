"""Imitation learning: train the ResNet18-dropout steering network with Huber loss.

Splits are by episode, never by frame (neighbouring frames are near-duplicates): the
episodes of the training maps are split into train and validation; every episode of the
held-out map is the evaluation set. Training uses the balanced samples; so do validation
and evaluation (the same label distribution as training).

One artifact folder ``build/<profile>/imitation/il-<key>/`` (see ``uarl.artifacts``):
``member_<k>.pt`` (the best checkpoint by validation loss of ensemble member k, trained
with seed ``seed + k`` on the same split; member 0 is the IL network), ``history_<k>.csv``
(loss per epoch), ``splits.npz``, ``metrics.json`` and ``manifest.json`` (written last).
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
import torch
import torch.nn.functional as F
from tqdm import tqdm

from uarl import artifacts
from uarl.imitation.model import ResNet18Dropout
from uarl.plumbing import device
from uarl.scenario.data import SteeringDataset

if TYPE_CHECKING:  # annotations only: the config imports the risk estimators, which load IL members
    from uarl.config import ILConfig

HISTORY, METRICS, SPLITS = "history.csv", "metrics.json", "splits.npz"


def member_file(k: int) -> str:
    """The checkpoint of ensemble member k (member 0 is *the* IL network)."""
    return f"member_{k}.pt"


def member_history(k: int) -> str:
    return f"history_{k}.csv"


import multiprocessing as mp

from uarl.plumbing import die_with_parent, seed_everything  # noqa: E402,F401 - seeding (uarl.plumbing)


def split_by_episode(samples: pd.DataFrame, kept: np.ndarray, heldout_map: str, val_fraction: float, seed: int) -> dict[str, np.ndarray]:
    """Indices (into the dataset) of train / val / eval, whole episodes at a time."""
    maps = sorted(samples["map"].unique())
    if heldout_map not in maps:
        raise ValueError(f"heldout_map={heldout_map!r}: the dataset has no such map (maps: {maps}); collect it in 01_data")
    if len(maps) < 2:
        raise ValueError(f"the dataset has only the held-out map {heldout_map!r}: no training maps")
    sub = samples.iloc[kept]
    eval_idx = kept[(sub["map"] == heldout_map).to_numpy()]
    train_rows = sub[sub["map"] != heldout_map]
    episodes = train_rows[["map", "episode"]].drop_duplicates().sort_values(["map", "episode"]).to_numpy().tolist()
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(episodes))
    n_val = max(1, int(round(val_fraction * len(episodes))))
    if n_val >= len(episodes):
        raise ValueError(f"only {len(episodes)} training episodes: too few to split off validation episodes")
    val_eps = {tuple(episodes[i]) for i in order[:n_val]}
    key = list(zip(train_rows["map"], train_rows["episode"]))
    is_val = np.array([k in val_eps for k in key])
    train_kept = kept[(sub["map"] != heldout_map).to_numpy()]
    return {"train": train_kept[~is_val], "val": train_kept[is_val], "eval": eval_idx}


def _batches(index: np.ndarray, batch_size: int, rng: np.random.Generator):
    """Shuffled training batches (each sorted: a faster gather from the image array)."""
    order = rng.permutation(index)
    for start in range(0, len(order), batch_size):
        yield np.sort(order[start : start + batch_size])


def random_flip(x: torch.Tensor, y: torch.Tensor, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Mirror each image left-right with probability 0.5 and negate its steering."""
    flip = torch.rand(x.shape[0], generator=generator) < 0.5
    flip = flip.to(x.device)
    x = torch.where(flip[:, None, None, None], x.flip(-1), x)
    y = torch.where(flip[:, None], -y, y)
    return x, y


@torch.no_grad()
def predict(model: ResNet18Dropout, images: np.ndarray, index: np.ndarray, batch_size: int = 512) -> np.ndarray:
    """Deterministic predictions (dropout off, BatchNorm in inference mode) of
    ``images[index]``, in the caller's order; the model's mode is restored afterwards."""
    dataset = SteeringDataset(images, np.zeros(len(images), np.float32), device=next(model.parameters()).device)
    index = np.asarray(index)
    was_training = model.training
    model.eval()
    try:
        out = [model(dataset.batch(index[i : i + batch_size])[0])[:, 0].cpu().numpy() for i in range(0, len(index), batch_size)]
    finally:
        model.train(was_training)
    return np.concatenate(out) if out else np.zeros(0, np.float32)


def predict_batch(model: ResNet18Dropout, images: np.ndarray) -> np.ndarray:
    """Deterministic predictions of a whole (small) batch of uint8 images."""
    return predict(model, images, np.arange(len(images)), batch_size=max(len(images), 1))


def train(
    cfg: ILConfig,
    seed: int,
    images: np.ndarray,
    steering: np.ndarray,
    splits: dict[str, np.ndarray],
    out_dir: str | os.PathLike,
    member: int = 0,
    progress: bool = True,
) -> tuple[ResNet18Dropout, pd.DataFrame, dict]:
    """Train one network with early stopping on validation loss into ``out_dir`` (a staging folder)."""
    out_dir = Path(out_dir)
    seed_everything(seed)
    dev = device(cfg.device)
    model = ResNet18Dropout(cfg.dropout, in_channels=images.shape[1], image_size=images.shape[2], width=cfg.width).to(dev)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    rng = np.random.default_rng(seed)
    gen = torch.Generator().manual_seed(seed)
    dataset = SteeringDataset(images, steering, device=dev)
    best, best_epoch, history = float("inf"), -1, []
    n_batches = -(-len(splits["train"]) // cfg.batch_size)
    for epoch in range(cfg.max_epochs):
        t0 = time.perf_counter()
        model.train()
        total, count = 0.0, 0
        bar = tqdm(_batches(splits["train"], cfg.batch_size, rng), total=n_batches, desc=f"member {member} epoch {epoch + 1}/{cfg.max_epochs}", disable=not progress, leave=False)
        for idx in bar:
            x, y = dataset.batch(idx)
            if cfg.flip:
                x, y = random_flip(x, y, gen)
            loss = F.huber_loss(model(x), y, delta=cfg.huber_delta)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            total += loss.item() * len(idx)
            count += len(idx)
            bar.set_postfix(loss=f"{total / count:.4f}")
        val_pred = predict(model, images, splits["val"])
        val_true = np.asarray(steering)[splits["val"]]
        val_loss = float(F.huber_loss(torch.from_numpy(val_pred), torch.from_numpy(val_true), delta=cfg.huber_delta))
        history.append({"epoch": epoch + 1, "train_loss": total / max(count, 1), "val_loss": val_loss,
                        "val_mse": float(np.mean((val_pred - val_true) ** 2)), "seconds": time.perf_counter() - t0})
        if progress:
            print(f"member {member} epoch {epoch + 1}: train {history[-1]['train_loss']:.4f}  val {val_loss:.4f}  ({history[-1]['seconds']:.0f} s)")
        if np.isfinite(val_loss) and val_loss < best:
            best, best_epoch = val_loss, epoch + 1
            save_checkpoint(model, cfg, out_dir / member_file(member), seed=seed, epoch=best_epoch, val_loss=best)
        elif epoch + 1 - best_epoch >= cfg.patience:
            break
    if best_epoch < 0:
        raise RuntimeError(f"member {member}: no epoch gave a finite validation loss (diverged?): nothing saved")
    model = load_checkpoint(out_dir / member_file(member), device=dev)[0]
    history = pd.DataFrame(history)
    with artifacts.atomic_path(out_dir / member_history(member)) as tmp:
        history.to_csv(tmp, index=False)
    return model, history, {"best_epoch": best_epoch, "best_val_loss": best}


def save_checkpoint(model: ResNet18Dropout, cfg: ILConfig, path: Path, seed: int = 0, **extra) -> None:
    payload = {
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "config": cfg.model_dump(mode="json"),
        "seed": seed,
        "architecture": {"in_channels": model.in_channels, "image_size": model.image_size, "width": model.width, "dropout": cfg.dropout},
        **extra,
    }
    with artifacts.atomic_path(path) as tmp:
        torch.save(payload, tmp)


def load_checkpoint(path: str | os.PathLike, device: torch.device | str = "cpu", image_size: int | None = None, in_channels: int | None = None) -> tuple[ResNet18Dropout, dict]:
    """Load the IL network; check it fits the expected camera (size, channels)."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no IL checkpoint at {path}: run notebooks/02_imitation first (make smoke or make paper)")
    try:
        payload = torch.load(path, map_location=device, weights_only=False)
        arch = payload["architecture"]
    except Exception as e:  # noqa: BLE001
        raise ValueError(f"{path} is not a uarl IL checkpoint ({e})") from e
    if image_size is not None and arch["image_size"] != image_size:
        raise ValueError(f"{path} was trained on {arch['image_size']}px images, but image_size={image_size}; retrain (02_imitation) or use image_size={arch['image_size']}")
    if in_channels is not None and arch["in_channels"] != in_channels:
        raise ValueError(f"{path} expects {arch['in_channels']} input channels, got {in_channels}")
    model = ResNet18Dropout(arch["dropout"], in_channels=arch["in_channels"], image_size=arch["image_size"], width=arch["width"])
    model.load_state_dict(payload["state_dict"])
    model.to(device).eval()
    return model, payload


def load_member(il_dir: str | os.PathLike, k: int, device: torch.device | str = "cpu", **check) -> tuple[ResNet18Dropout, dict]:
    """Ensemble member k of an IL artifact folder (member 0: the IL network)."""
    path = Path(il_dir) / member_file(k)
    if not path.exists():
        n = len(list(Path(il_dir).glob("member_*.pt")))
        raise FileNotFoundError(f"no {path}: the IL artifact has {n} member(s); raise il.ensemble_size to >= {k + 1} (02_imitation)")
    return load_checkpoint(path, device=device, **check)


def _train_member(job: tuple) -> tuple[int, dict]:
    cfg, seed, demos_path, splits, out_dir, member, progress = job
    torch.set_num_threads(1)  # one thread per member: faster than members sharing threads, and the same numbers
    with np.load(demos_path) as z:
        images, steering = z["images"], z["steering"]
    model, _, best = train(cfg, seed, images, steering, splits, out_dir, member=member, progress=progress)
    return member, {**best, **{s: regression_metrics(steering[splits[s]], predict(model, images, splits[s])) for s in ("val", "eval")}}


def train_ensemble(cfg: ILConfig, seed: int, demos_path: str | os.PathLike, splits: dict[str, np.ndarray],
                   out_dir: str | os.PathLike, progress: bool = True) -> dict:
    """Train the ``cfg.ensemble_size`` members (seeds seed, seed+1, ...), up to ``cfg.workers``
    at a time in processes that die with their parent; returns each member's metrics."""
    k = cfg.ensemble_size
    workers = min(cfg.workers or os.cpu_count() or 1, k)
    jobs = [(cfg, seed + m, str(demos_path), splits, str(out_dir), m, progress and workers == 1) for m in range(k)]
    bar = tqdm(total=k, desc="ensemble members", unit="net", disable=not progress)
    out = {}
    if workers == 1:
        for job in jobs:
            m, metrics = _train_member(job)
            out[m] = metrics
            bar.update()
    else:
        with mp.get_context("spawn").Pool(workers, initializer=die_with_parent) as pool:
            for m, metrics in pool.imap_unordered(_train_member, jobs):
                out[m] = metrics
                bar.update()
                bar.set_postfix(last=f"member {m}: val RMSE {metrics['val']['RMSE']:.3f}")
    bar.close()
    return {f"member_{m}": out[m] for m in sorted(out)}


def regression_metrics(y: np.ndarray, pred: np.ndarray) -> dict[str, float]:
    mse = float(np.mean((np.asarray(y) - np.asarray(pred)) ** 2))
    return {"MSE": mse, "RMSE": float(np.sqrt(mse)), "L1": float(np.mean(np.abs(np.asarray(y) - pred))), "n": int(len(y))}
