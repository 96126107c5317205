"""Imitation learning: train the ResNet18-dropout steering network with Huber loss.

Splits are by episode, never by frame (neighbouring frames are near-duplicates): the
episodes of the training maps are split into train and validation; every episode of the
held-out map is the evaluation set. Training uses the balanced samples; so do validation
and evaluation (the same label distribution as training).

Artifacts under ``build/<profile>/imitation/``: ``best.pt`` (the best checkpoint by
validation loss, with its config and the dataset manifest), ``history.csv`` (loss per
epoch), ``metrics.json`` (validation and evaluation MSE/RMSE), ``splits.npz`` and
``imitation.json`` (the manifest).
"""

from __future__ import annotations

import os
import random
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import torch
import torch.nn.functional as F
from tqdm import tqdm

from uarl import artifacts
from uarl.data import SteeringDataset
from uarl.model import ResNet18Dropout, check_dropout, device

CHECKPOINT, HISTORY, METRICS, SPLITS, MANIFEST = "best.pt", "history.csv", "metrics.json", "splits.npz", "imitation.json"


@dataclass
class ILConfig:
    """Training of the IL network."""

    heldout_map: str = "large"
    """Map whose episodes form the evaluation set (never trained or validated on)."""
    dropout: float = 0.3
    """Dropout rate during training (MC evaluation may use another, Table I)."""
    width: int = 64
    """Channels of the first ResNet stage (64 is ResNet18; 32 halves every stage)."""
    huber_delta: float = 1.0
    lr: float = 1e-3
    weight_decay: float = 1e-5
    batch_size: int = 128
    max_epochs: int = 20
    patience: int = 4
    """Stop after this many epochs without a better validation loss."""
    val_fraction: float = 0.2
    """Fraction of the training maps' episodes held out for validation."""
    flip: bool = True
    """Augment with mirrored images and negated steering (p = 0.5 per sample)."""
    seed: int = 0
    device: str = "auto"

    def __post_init__(self) -> None:
        check_dropout(self.dropout, "dropout")
        if self.huber_delta <= 0:
            raise ValueError(f"huber_delta={self.huber_delta}: must be > 0")
        if not (0.0 < self.val_fraction < 1.0):
            raise ValueError(f"val_fraction={self.val_fraction}: must be in (0, 1)")
        for name in ("batch_size", "max_epochs", "patience", "width"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name}={getattr(self, name)}: must be >= 1")
        if self.lr <= 0:
            raise ValueError(f"lr={self.lr}: must be > 0")


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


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


def _batches(index: np.ndarray, batch_size: int, rng: np.random.Generator | None):
    order = rng.permutation(index) if rng is not None else index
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
    """Deterministic predictions (dropout off, BatchNorm in inference mode)."""
    dataset = SteeringDataset(images, np.zeros(len(images), np.float32), device=next(model.parameters()).device)
    model.eval()
    out = [model(dataset.batch(idx)[0])[:, 0].cpu().numpy() for idx in _batches(index, batch_size, None)]
    return np.concatenate(out) if out else np.zeros(0, np.float32)


def train(
    cfg: ILConfig,
    images: np.ndarray,
    steering: np.ndarray,
    splits: dict[str, np.ndarray],
    out_dir: str | os.PathLike,
    dataset_manifest: dict,
    progress: bool = True,
) -> tuple[ResNet18Dropout, pd.DataFrame, dict]:
    """Train with early stopping on validation loss; save the best checkpoint atomically."""
    out_dir = Path(out_dir)
    seed_everything(cfg.seed)
    dev = device(cfg.device)
    model = ResNet18Dropout(cfg.dropout, in_channels=images.shape[1], image_size=images.shape[2], width=cfg.width).to(dev)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    rng = np.random.default_rng(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    dataset = SteeringDataset(images, steering, device=dev)
    best, best_epoch, history = float("inf"), -1, []
    n_batches = -(-len(splits["train"]) // cfg.batch_size)
    for epoch in range(cfg.max_epochs):
        t0 = time.perf_counter()
        model.train()
        total, count = 0.0, 0
        bar = tqdm(_batches(splits["train"], cfg.batch_size, rng), total=n_batches, desc=f"epoch {epoch + 1}/{cfg.max_epochs}", disable=not progress, leave=False)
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
            print(f"epoch {epoch + 1}: train {history[-1]['train_loss']:.4f}  val {val_loss:.4f}  ({history[-1]['seconds']:.0f} s)")
        if val_loss < best:
            best, best_epoch = val_loss, epoch + 1
            save_checkpoint(model, cfg, out_dir / CHECKPOINT, dataset_manifest, epoch=best_epoch, val_loss=best)
        elif epoch + 1 - best_epoch >= cfg.patience:
            break
    model = load_checkpoint(out_dir / CHECKPOINT, device=dev)[0]
    history = pd.DataFrame(history)
    with artifacts.atomic_path(out_dir / HISTORY) as tmp:
        history.to_csv(tmp, index=False)
    return model, history, {"best_epoch": best_epoch, "best_val_loss": best}


def save_checkpoint(model: ResNet18Dropout, cfg: ILConfig, path: Path, dataset_manifest: dict, **extra) -> None:
    payload = {
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "config": asdict(cfg),
        "architecture": {"in_channels": model.in_channels, "image_size": model.image_size, "width": model.width, "dropout": cfg.dropout},
        "dataset": dataset_manifest.get("params"),
        "manifest": artifacts.manifest("il_checkpoint", asdict(cfg), cfg.seed),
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


def regression_metrics(y: np.ndarray, pred: np.ndarray) -> dict[str, float]:
    mse = float(np.mean((np.asarray(y) - np.asarray(pred)) ** 2))
    return {"MSE": mse, "RMSE": float(np.sqrt(mse)), "L1": float(np.mean(np.abs(np.asarray(y) - pred))), "n": int(len(y))}
