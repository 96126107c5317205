"""The perception network: a small CNN from the frame and the speed to the affordances.

Four stride-2 convolutions (64 -> 4 px), a fully connected layer that also reads the speed
(closing speeds need it: a parked car closes at the ego's own speed), one linear read-out
per affordance (``uarl.scenario.affordances.NAMES``, in their scaled units). Trained with
the Huber loss, Adam, whole episodes held out for validation; the held-out map is scored,
never trained on.

Why a separate CNN and not a head on the IL network (``docs/perception.md`` has the numbers):
the IL network's frozen features read the lateral offset at R^2 0.19 (``results/tuning/
feature_probe.md``), so a head would need the ResNet retrained on the new targets, and its
forward costs several times this network's per step; the paper's uncertainty signal stays the
IL network's MC dropout, unchanged, so 03 and 04 need no re-run.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from tqdm import tqdm

from uarl import artifacts
from uarl.plumbing import device as pick
from uarl.scenario import affordances as A

MODEL = "perception.pt"
METRICS = "metrics.csv"
HISTORY = "history.csv"
EPISODES = "episodes.csv"


def network(width: int = 32, outputs: int = len(A.NAMES)):
    import torch
    from torch import nn

    class Perception(nn.Module):
        def __init__(self, width: int, outputs: int) -> None:
            super().__init__()
            w = width
            self.conv = nn.Sequential(
                nn.Conv2d(3, w, 5, stride=2, padding=2), nn.ReLU(),
                nn.Conv2d(w, 2 * w, 3, stride=2, padding=1), nn.ReLU(),
                nn.Conv2d(2 * w, 2 * w, 3, stride=2, padding=1), nn.ReLU(),
                nn.Conv2d(2 * w, 4 * w, 3, stride=2, padding=1), nn.ReLU(),
                nn.AdaptiveAvgPool2d(4), nn.Flatten())
            self.fc = nn.Sequential(nn.Linear(4 * w * 16 + 1, 256), nn.ReLU(), nn.Linear(256, outputs))
            self.width = width

        def forward(self, images, speed):
            """``images`` float (B, 3, H, W) in [0, 1], ``speed`` (B, 1) in m/s -> (B, len(NAMES))."""
            return self.fc(torch.cat([self.conv(images), speed / 10.0], dim=1))

    return Perception(width, outputs)


def _batch(images: np.ndarray, speed: np.ndarray, idx, device):
    import torch

    x = torch.from_numpy(np.ascontiguousarray(images[idx])).to(device).float().div_(255.0)
    v = torch.from_numpy(np.ascontiguousarray(speed[idx], dtype=np.float32)).to(device).reshape(-1, 1)
    return x, v


def predict(model, images: np.ndarray, speed: np.ndarray, batch: int = 512, device="cpu") -> np.ndarray:
    import torch

    model.eval()
    out = []
    with torch.inference_mode():
        for i in range(0, len(images), batch):
            x, v = _batch(images, speed, np.arange(i, min(i + batch, len(images))), device)
            out.append(model(x, v).float().cpu().numpy())
    return np.concatenate(out) if out else np.zeros((0, model.fc[-1].out_features), np.float32)


def split(data: dict, train_maps, val_fraction: float, seed: int) -> dict[str, np.ndarray]:
    """Indices of train / val (whole episodes of the training maps) and heldout (the other map's)."""
    rng = np.random.default_rng([seed, 0xF00D])
    out = {"train": [], "val": []}
    for m in train_maps:
        eps = np.unique(data["episode"][data["map"] == m])
        n_val = max(1, int(round(val_fraction * len(eps)))) if len(eps) > 1 else 0
        val = set(rng.permutation(eps)[:n_val].tolist())
        rows = np.flatnonzero(data["map"] == m)
        is_val = np.isin(data["episode"][rows], list(val))
        out["val"].append(rows[is_val])
        out["train"].append(rows[~is_val])
    out = {k: np.concatenate(v) for k, v in out.items()}
    out["heldout"] = np.flatnonzero(~np.isin(data["map"], list(train_maps)))
    return out


def train(data: dict, idx: dict, cfg, seed: int, device: str = "cpu", progress: bool = True):
    """Train on ``idx["train"]``; keep the weights of the epoch with the best validation loss. -> (model, history)."""
    import torch
    torch.manual_seed(seed)
    model = network(cfg.width, data["labels"].shape[1]).to(device)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.learning_rate)
    loss_fn = torch.nn.SmoothL1Loss()
    y_all = torch.from_numpy(data["labels"])
    rng = np.random.default_rng([seed, 0xBA7C])
    best, best_state, history = np.inf, None, []
    train_idx, val_idx = idx["train"], idx["val"] if len(idx["val"]) else idx["train"]
    bar = tqdm(range(cfg.epochs), desc="perception network", unit="epoch", disable=not progress)
    for epoch in bar:
        model.train()
        order = rng.permutation(train_idx)
        total = 0.0
        for i in range(0, len(order), cfg.batch_size):
            b = order[i:i + cfg.batch_size]
            x, v = _batch(data["images"], data["speed"], b, device)
            loss = loss_fn(model(x, v), y_all[b].to(device))
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(b)
        pred = predict(model, data["images"][val_idx], data["speed"][val_idx], device=device)
        val = float(loss_fn(torch.from_numpy(pred), y_all[val_idx]))
        history.append({"epoch": epoch, "train_loss": total / len(order), "val_loss": val})
        bar.set_postfix(train=f"{total / len(order):.4f}", val=f"{val:.4f}")
        if val < best:
            best, best_state = val, {k: t.detach().clone() for k, t in model.state_dict().items()}
    model.load_state_dict(best_state)
    return model.eval(), pd.DataFrame(history)


def scores(pred: np.ndarray, labels: np.ndarray, kind: str = A.DEFAULT_SET) -> dict[str, float]:
    """Per affordance of set ``kind``: R^2 (continuous) or AUROC (the presence flags; NaN where one class is absent)."""
    from sklearn.metrics import roc_auc_score

    out, aff = {}, A.get(kind)
    for j, n in enumerate(aff.names):
        y, p = labels[:, j].astype(np.float64), pred[:, j].astype(np.float64)
        if n in aff.events:
            out[n] = float(roc_auc_score(y > 0.5, p)) if 0 < (y > 0.5).sum() < len(y) else np.nan
        else:
            var = np.var(y)
            out[n] = float(1.0 - np.mean((y - p) ** 2) / var) if var > 1e-12 else np.nan
    return out


def metrics(model, data: dict, idx: dict, device: str = "cpu", kind: str = A.DEFAULT_SET) -> pd.DataFrame:
    """One row per affordance (of set ``kind``): its metric (R^2 or AUROC) on the validation episodes and on the
    held-out map, and the RMSE in SI units."""
    rows, aff = {}, A.get(kind)
    for part in ("val", "heldout"):
        i = idx[part]
        if not len(i):
            continue
        pred = predict(model, data["images"][i], data["speed"][i], device=device)
        sc = scores(pred, data["labels"][i], kind)
        rmse = np.sqrt(np.mean((aff.to_si(pred) - aff.to_si(data["labels"][i])) ** 2, axis=0))
        for j, n in enumerate(aff.names):
            rows.setdefault(n, {"affordance": n, "metric": "AUROC" if n in aff.events else "R2"})
            rows[n][f"{part}"] = sc[n]
            rows[n][f"{part}_rmse_si"] = float(rmse[j])
            rows[n][f"{part}_label_sd_si"] = float(np.std(aff.to_si(data["labels"][i])[:, j]))
    return pd.DataFrame(list(rows.values()))


def save(model, path, kind: str = A.DEFAULT_SET) -> None:
    import torch

    with artifacts.atomic_path(path) as tmp:
        torch.save({"width": model.width, "names": list(A.get(kind).names), "state_dict": model.state_dict()}, tmp)


def load(path, device: str = "cpu"):
    """The network of ``path`` (it predicts one of the affordance sets, ``names`` in its file)."""
    import torch

    blob = torch.load(path, map_location=device, weights_only=False)
    sets = {tuple(s.names): s.name for s in A.SETS.values()}
    if tuple(blob["names"]) not in sets:
        raise ValueError(f"{path}: predicts {blob['names']}, which is none of this code's affordance sets "
                         f"{sorted(A.SETS)}: rebuild it")
    model = network(blob["width"], len(blob["names"])).to(device)
    model.load_state_dict(blob["state_dict"])
    model.affordances = sets[tuple(blob["names"])]
    return model.eval()


class PerceptionEncoder:
    """The frozen perception network as the agent's eyes: ``encoder(images uint8 (B, 3, H, W), speed (B, 1))
    -> (B, len(NAMES))`` float32 predictions (eval mode, no gradient)."""

    def __init__(self, perception_dir, device: str = "auto") -> None:
        import torch

        self.device = pick(device)
        self.model = load(Path(perception_dir) / MODEL, self.device)
        self.affordances = self.model.affordances
        """The affordance set it predicts (``uarl.scenario.affordances.SETS``)."""
        self.dim = len(A.get(self.affordances))
        self._torch = torch

    @classmethod
    def of(cls, spec) -> "PerceptionEncoder":
        """A run's (``uarl.encoders``: ``perception``): the network its inputs name, on the run's device."""
        return cls(spec.input_dirs["perception"], device=spec.study.run.device)

    def __call__(self, images: np.ndarray, speed: np.ndarray) -> np.ndarray:
        torch = self._torch
        with torch.inference_mode():
            x = torch.from_numpy(np.ascontiguousarray(images)).to(self.device).float().div_(255.0)
            v = torch.from_numpy(np.ascontiguousarray(speed, dtype=np.float32)).to(self.device).reshape(-1, 1)
            return self.model(x, v).float().cpu().numpy()


def build(study, d, progress: bool = True) -> None:
    """The perception artifact's files in folder ``d``: rollouts -> network -> held-out metrics."""
    import torch

    from uarl.perception.data import Rollouts, collect
    p = study.perception
    data, summaries = collect(Rollouts.of(study), progress=progress)
    idx = split(data, study.env.train_maps, p.val_fraction, study.seed)
    dev = pick(p.device)
    if dev.type == "cpu" and p.threads:
        torch.set_num_threads(p.threads)
    model, history = train(data, idx, p, study.seed, device=dev, progress=progress)
    save(model, d / MODEL, p.affordances)
    met = metrics(model, data, idx, device=dev, kind=p.affordances)
    for name, df in ((METRICS, met), (HISTORY, history), (EPISODES, pd.DataFrame(summaries))):
        with artifacts.atomic_path(d / name) as tmp:
            df.to_csv(tmp, index=False, float_format=artifacts.CSV_FLOAT)
    artifacts.write_json(d / "split.json", {k: int(len(v)) for k, v in idx.items()})
