"""What the agent's observation says about the scene: linear read-outs of the frozen IL features.

The tuned agents end 35-52% of their late-training episodes in a collision and 24-43% off the road
(``results/tuning/summary.csv``). Is what they would need to see in what they see? On states the
perturbed expert drives (``uarl.procedures.risk_study.rollouts``: held steering drifts and disabled braking, so
that gaps close and the car leaves the lane centre), a cross-validated linear read-out (ridge for a
quantity, a linear probability model for an event; folds by whole episodes) predicts each scene quantity from

* ``il_features``: the frozen IL network's pooled features, what actor and critic see
  (``uarl.imitation.features.ILFeatures``, float32, eager);
* ``il_features_2x2``: the same last-stage activations pooled to 2 x 2 instead of 1 x 1 (where in the
  picture they come from kept; 4x the numbers);
* ``pixels``: the camera image itself, average-pooled to 16 x 16 x 3 (the same read-out on the raw
  picture: what a linear model can find in the image at all).

Scores: R^2 out of fold for a quantity, AUROC for an event. A target the features carry far worse than
the pixels is information the frozen encoder drops. Written atomically beside a manifest:

    python -m uarl.procedures.probe --profile paper --episodes-per-map 12   # results/tuning/feature_probe.{csv,md}
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from uarl import artifacts
from uarl.imitation.features import ILFeatures
from uarl.paths import ROOT
from uarl.procedures import USER_ERRORS, failed
from uarl.procedures import risk_study as riskstudy
from uarl.stages import Stages

OUT = ROOT / "results" / "tuning"
NAME = "feature_probe"
GAP_CAP = 50.0
"""Gaps beyond this (m) count as this: nothing ahead within the camera's reach matters the same."""
TARGETS = {
    "lateral_offset": ("quantity", lambda r: r["lateral_offset"].to_numpy(float)),
    "abs_lateral_offset": ("quantity", lambda r: r["lateral_offset"].abs().to_numpy(float)),
    "gap_ahead": ("quantity", lambda r: np.minimum(r["gap"].to_numpy(float), GAP_CAP)),
    "car_within_15m": ("event", lambda r: (r["gap"].to_numpy(float) < 15.0).astype(int)),
    "ttc_below_3s": ("event", lambda r: (r["ttc"].to_numpy(float) < 3.0).astype(int)),
    "others_in_view": ("event", lambda r: (r["others_in_view"].to_numpy(float) > 0).astype(int)),
    "expert_steering": ("quantity", lambda r: r["steering"].to_numpy(float)),
}
"""Target -> (kind, from the rollout rows). ``expert_steering``: what the IL network was trained on (its
steering under the perturbations included), the read-out's yardstick."""


def pooled_pixels(images: np.ndarray, size: int = 16) -> np.ndarray:
    """(n, 3 * size * size) float32: the images average-pooled to ``size`` x ``size``, scaled to [0, 1]."""
    n, c, h, w = images.shape
    if h % size or w % size:
        raise ValueError(f"image size {h}x{w}: not a multiple of the pooled size {size}")
    x = images.reshape(n, c, size, h // size, size, w // size).astype(np.float32).mean(axis=(3, 5)) / 255.0
    return x.reshape(n, -1)


ALPHAS = np.logspace(-1, 5, 13)
"""The ridge penalties tried (on standardised inputs)."""


def _ridge_path(Xtr: np.ndarray, Ytr: np.ndarray, Xte: np.ndarray) -> np.ndarray:
    """Ridge predictions for ``Xte`` at every penalty in ``ALPHAS``, every target column at once: (alphas, m, T).
    One SVD of the standardised training inputs serves every penalty and target (sklearn's ``RidgeCV`` with
    grouped folds refits per penalty: at 1,024 inputs the probe took > 20 min beside the study's runs)."""
    mu, sd = Xtr.mean(0), Xtr.std(0)
    sd[sd == 0] = 1.0
    U, sv, Vt = np.linalg.svd((Xtr - mu) / sd, full_matrices=False)
    ym = Ytr.mean(0)
    UtY, BV = U.T @ (Ytr - ym), ((Xte - mu) / sd) @ Vt.T
    return np.stack([BV @ ((sv / (sv**2 + a))[:, None] * UtY) + ym for a in ALPHAS])


def readouts(X: np.ndarray, targets: dict[str, tuple[str, np.ndarray]], groups: np.ndarray, folds: int) -> dict[str, float]:
    """Out-of-fold scores of a linear read-out of every target from ``X``: R^2 for a ``quantity``, AUROC for an
    ``event`` (a linear probability model: ridge on the 0/1 label, its ranking scored); NaN where an event never or
    always happens. Outer folds by whole episodes; each target's penalty is chosen inside each training fold by a
    second split by episodes (states of one episode are alike: a per-state choice would overfit)."""
    from sklearn.metrics import r2_score, roc_auc_score
    from sklearn.model_selection import GroupKFold

    for name, (kind, _) in targets.items():
        if kind not in ("quantity", "event"):
            raise ValueError(f"target {name!r}: kind={kind!r}: allowed 'quantity', 'event'")
    names = list(targets)
    Y = np.column_stack([np.asarray(targets[n][1], float) for n in names])
    X = np.asarray(X, float)
    pred = np.full(Y.shape, np.nan)
    for train, test in GroupKFold(n_splits=folds).split(X, Y, groups):
        inner = GroupKFold(n_splits=min(3, len(np.unique(groups[train])))).split(X[train], Y[train], groups[train])
        err = np.zeros((len(ALPHAS), Y.shape[1]))
        for a, b in inner:
            path = _ridge_path(X[train][a], Y[train][a], X[train][b])
            err += ((path - Y[train][b][None]) ** 2).sum(axis=1)
        best = err.argmin(axis=0)
        path = _ridge_path(X[train], Y[train], X[test])
        pred[test] = path[best, :, np.arange(Y.shape[1])].T
    out = {}
    for j, n in enumerate(names):
        y, kind = Y[:, j], targets[n][0]
        if kind == "event":
            out[n] = float(roc_auc_score(y, pred[:, j])) if len(np.unique(y)) == 2 else float("nan")
        else:
            out[n] = float(r2_score(y, pred[:, j]))
    return out


def readout(X: np.ndarray, y: np.ndarray, kind: str, groups: np.ndarray, folds: int) -> float:
    """``readouts`` of one target."""
    return readouts(X, {"target": (kind, y)}, groups, folds)["target"]


def probe(rows: pd.DataFrame, inputs: dict[str, np.ndarray], folds: int = 5) -> pd.DataFrame:
    """One row per target: its kind, metric, the share of states where an event happens (or the quantity's sd),
    and the read-out's score from each input (``inputs``: name -> (n, d) array aligned with ``rows``)."""
    groups = rows["episode_id"].to_numpy()
    if len(np.unique(groups)) < folds:
        raise ValueError(f"{len(np.unique(groups))} episodes: the read-out needs at least folds={folds}")
    targets = {name: (kind, target(rows)) for name, (kind, target) in TARGETS.items()}
    scores = {}
    for label, X in inputs.items():
        if len(X) != len(rows):
            raise ValueError(f"input {label!r}: {len(X)} rows for {len(rows)} states")
        scores[label] = readouts(X, targets, groups, folds)
    out = [{"target": name, "kind": kind, "metric": "AUROC" if kind == "event" else "R2",
            "base_rate_or_sd": float(y.mean()) if kind == "event" else float(y.std()), "states": len(y),
            **{label: scores[label][name] for label in inputs}} for name, (kind, y) in targets.items()]
    return pd.DataFrame(out).set_index("target")


def features_of(images: np.ndarray, il_dir: Path, grid: int = 1, chunk: int = 64) -> np.ndarray:
    """The frozen IL network's last-stage activations of every image average-pooled to ``grid`` x ``grid`` (float32,
    eager). ``grid`` 1: exactly the features the RL agents of every committed profile see (``ILFeatures``); 2: the
    same activations keeping which quarter of the picture they come from (4x the numbers)."""

    enc = ILFeatures(il_dir, "cpu")
    fn = enc if grid == 1 else (lambda x: enc.pooled(x, grid))
    return np.concatenate([fn(images[i:i + chunk]) for i in range(0, len(images), chunk)])


def run(profile: str, episodes_per_map: int, folds: int = 5, workers: int = 0, out: Path = OUT,
        require_clean: bool = True, il: artifacts.Artifact | None = None) -> pd.DataFrame:
    """Drive the perturbed expert on the profile's training maps, read the scene out of features and pixels, write
    (from a committed work tree only where ``require_clean``: the manifest names the commit). ``il``: the IL
    artifact whose features are read (default: the profile's, built)."""
    if episodes_per_map < 1:
        raise ValueError(f"episodes_per_map={episodes_per_map}: allowed >= 1")
    if folds < 2:
        raise ValueError(f"folds={folds}: allowed >= 2")
    if require_clean:
        artifacts.require_clean_tree(profile)
    stages = Stages(profile)
    study = stages.study
    il = il or stages.il
    rows, images = riskstudy.rollouts(["perturbed_expert"], list(study.env.train_maps), episodes_per_map, study.seed + 7,
                                      study.env.image_size, study.env.env_kwargs(study.run.duration), workers=workers)
    if images.reshape(len(images), -1).std(axis=1).min() == 0:
        raise ValueError("a blank camera image in the probe's rollouts: the camera did not draw")
    table = probe(rows, {"il_features": features_of(images, il.dir), "il_features_2x2": features_of(images, il.dir, grid=2),
                         "pixels": pooled_pixels(images)}, folds)
    out.mkdir(parents=True, exist_ok=True)
    files = artifacts.write_table(table, out, NAME, floatfmt=".3f")
    manifest = {"what": "linear read-outs of the scene from the frozen IL features and from the pooled pixels (uarl.procedures.probe)",
                "profile": profile, "episodes_per_map": episodes_per_map, "maps": list(study.env.train_maps),
                "folds": folds, "states": int(len(rows)), "episodes": int(rows["episode_id"].nunique()),
                "rollout_seed": study.seed + 7, "imitation": il.content_hash, "git_commit": artifacts.git_commit(),
                "files": {f.name: artifacts.sha256_file(f) for f in files}, "machine": artifacts.machine()}
    artifacts.write_json(out / f"{NAME}.json", manifest)
    return table


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m uarl.procedures.probe", description=__doc__.split("\n")[0])
    ap.add_argument("--profile", default="paper")
    ap.add_argument("--episodes-per-map", type=int, default=12)
    ap.add_argument("--folds", type=int, default=5)
    ap.add_argument("--workers", type=int, default=0)
    args = ap.parse_args(argv)
    try:
        table = run(args.profile, args.episodes_per_map, args.folds, args.workers)
    except USER_ERRORS as e:
        return failed(e)
    print(table.to_string())
    return 0


if __name__ == "__main__":
    sys.exit(main())
