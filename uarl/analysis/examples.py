"""The examples the figures show (Figs. 5 and 6, one animation per condition), chosen by stated rules (``RULES``)
from the runs' recordings, saved under ``results/<profile>/examples/`` and read back only for runs of the study."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from uarl import artifacts
from uarl.artifacts import ArtifactError, digest
from uarl.rl import logs



ANIMATION_FRAMES = 80


RULES = {
    "animation": ("per condition: among its recorded training episodes (environment 0, every seed) that end in a "
                  "collision, the one with the median impact speed (the lower median; order: speed, seed, episode); "
                  f"its last {ANIMATION_FRAMES} frames"),
    "fig5": ("among the uncertainty-aware condition's recorded collision episodes, the one whose Var at the collision "
             "frame is the median (the lower median); thumbnails at 4 frames evenly spaced over its last 40"),
    "fig6": ("one state drawn at random (the study seed) from the condition's recorded frames that the estimator scored, "
             "with no other car in view and |lateral offset| < 1 m, and three drawn at random from its recorded collision "
             "frames (always scored)"),
}


def _lower_median(items: list, key) -> object:
    items = sorted(items, key=key)
    return items[(len(items) - 1) // 2] if items else None


def select_examples(runs, treatment: str | None, seed: int) -> dict[str, dict]:
    """The recorded episodes and states the figures show, by ``RULES`` (reads the runs' recordings)."""
    from uarl.scenario.sim import pixels_of_others

    recs: dict[str, list] = {}
    for r in runs:
        for rec in logs.load_recordings(r.artifact.dir, r.study.run.risk_every):
            rec.update(run=r.artifact.dir.name, key=r.artifact.key)
            recs.setdefault(r.condition.name, []).append(rec)
    out = {}
    for cond, rs in recs.items():
        crashes = [x for x in rs if x["termination"] == "collision"]
        pick = _lower_median(crashes, key=lambda x: (float(x["speed"][-1]), x["seed"], x["episode"]))
        if pick is not None:
            n = len(pick["speed"])
            cut = slice(max(0, n - ANIMATION_FRAMES), n)
            out[f"animation_{cond}"] = {**{k: (v[cut] if isinstance(v, np.ndarray) else v) for k, v in pick.items()},
                                        "rule": RULES["animation"], "first_frame": cut.start}
    if treatment in recs:
        rs = recs[treatment]
        crashes = [x for x in rs if x["termination"] == "collision" and np.isfinite(x["signal"][-1])]
        pick = _lower_median(crashes, key=lambda x: (float(x["signal"][-1]), x["seed"], x["episode"]))
        if pick is not None:
            out["fig5"] = {**pick, "rule": RULES["fig5"]}
        rng = np.random.default_rng([seed, 0xF16])
        frames = [(x, i) for x in rs for i in range(len(x["signal"])) if x["scored"][i] and np.isfinite(x["signal"][i])]
        calm = [(x, i) for x, i in frames if pixels_of_others(x["images"][i]) == 0 and abs(x["lateral_offset"][i]) < 1.0]
        ends = [(x, len(x["signal"]) - 1) for x in crashes]
        chosen = []
        if calm:
            chosen.append(("normal driving (low risk)", calm[rng.integers(len(calm))]))
        for j in rng.permutation(len(ends))[:3]:
            x, i = ends[j]
            chosen.append((f"at collision ({x['hit']})" if x["hit"] else "at collision", (x, i)))
        if chosen:
            out["fig6"] = {"images": np.stack([x["images"][i] for _, (x, i) in chosen]),
                           "signal": np.array([x["signal"][i] for _, (x, i) in chosen], dtype=np.float32),
                           "labels": [lab for lab, _ in chosen], "runs": [x["run"] for _, (x, _i) in chosen],
                           "episodes": [int(x["episode"]) for _, (x, _i) in chosen], "rule": RULES["fig6"],
                           "key": ",".join(sorted({x["key"] for _, (x, _i) in chosen}))}
    return out


def examples_home(P, overrides: dict, runs):
    """Where a study's examples live: the profile's committed folder (``results/<profile>/examples``) for the
    profile's own study; for an experiment (any override: another dropout rate, a subset of the seeds) a build
    folder named by its runs' identities, so that it never re-selects, or is checked against, the examples every
    study of the profile shares."""
    if not overrides:
        return Path(P.records).parent / "examples"
    return Path(P.root) / "examples" / digest(sorted(r.artifact.key for r in runs))[:12]


def save_examples(examples: dict[str, dict], directory) -> None:
    """One reproducible ``.npz`` per example (arrays + a JSON ``meta``), written atomically."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    for old in d.glob("*.npz"):
        if old.stem not in examples:
            old.unlink()
    for name, ex in examples.items():
        arrays = {k: v for k, v in ex.items() if isinstance(v, np.ndarray)}
        meta = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in ex.items() if not isinstance(v, np.ndarray)}
        artifacts.save_npz(d / f"{name}.npz", **arrays, meta=np.array(json.dumps(meta, sort_keys=True)))


def load_examples(directory, runs) -> dict[str, dict]:
    """The committed examples, each checked to come from one of ``runs`` (same run identity)."""
    keys = {r.artifact.key for r in runs}
    out = {}
    for f in sorted(Path(directory).glob("*.npz")):
        with np.load(f) as z:
            ex = {k: z[k] for k in z.files if k != "meta"}
            ex.update(json.loads(str(z["meta"])))
        stale = [k for k in str(ex.get("key", "")).split(",") if k not in keys]
        if stale:
            raise ArtifactError(f"{f}: comes from run(s) {stale} that are not runs of this study: re-select with the runs built")
        out[f.stem] = ex
    return out
