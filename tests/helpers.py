"""Small real artifacts and a tiny study for tests: IL members of a tiny network and a risk calibration
(``uarl.golden.tiny_il``), a study at the smallest scale that trains (``tiny_study``), the run-log checks."""

import json
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd

from uarl import config
from uarl.artifacts import Artifact
from uarl.golden import tiny_il  # noqa: F401
from uarl.rl import train as rl

TINY = {"run": {"total_steps": 400, "n_envs": 2, "duration": 8.0, "checkpoint_every": 100, "record_every": 3,
                "max_recorded": 5, "seeds": [3], **config.EDITION2_NUMERICS["run"]},
        "algo": {"buffer_size": 1000, "learning_starts": 60, "batch_size": 16, "net_arch": [16], "cnn_features": 16,
                 "encoder": "cnn", "actor_warmup": 0, **config.EDITION2_NUMERICS["algo"]},
        "conditions": [{"name": "baseline"},
                       {"name": "aware", "l_risk": 0.05, "risk": {"estimator": "mc_dropout", "params": {"N": 4}}}]}


def tiny_study(**sections):
    spec = json.loads(json.dumps(TINY))
    for k, v in sections.items():
        spec[k] = {**spec.get(k, {}), **v} if isinstance(v, dict) else v
    return config.validate(spec)


def run_paths(tmp_path):
    return SimpleNamespace(profile="test", rl=tmp_path / "rl", require_clean=False)


def il_artifacts(tmp_path, seed=0):
    """A real IL artifact (tiny members) and a calibration artifact, built like the notebooks do."""
    il = Artifact(root=tmp_path / "il", name="il", kind="imitation", params={"seed": seed}, behaviour={"il_network": 1})
    il.ensure(lambda d: tiny_il(d, members=1, seed=seed) and None)
    cal = Artifact(root=tmp_path / "cal", name="calibration", kind="risk_calibration", params={"seed": seed})
    cal.ensure(lambda d: [shutil.copy(f, d) for f in (il.dir / "calibration").iterdir()])
    return il, cal


def check_logs(run_dir: Path, total: int):
    ep = pd.read_csv(run_dir / rl.EPISODES)
    col = pd.read_csv(run_dir / rl.COLLISIONS)
    assert list(ep["episode"]) == list(range(len(ep))), "episodes lost or duplicated"
    assert ep["end_step"].is_monotonic_increasing and ep["end_step"].max() <= total
    assert sorted(col["episode"]) == sorted(ep[ep["collision"]]["episode"]), "collisions and episodes disagree"
    return ep, col


def check_steps(run_dir: Path, ep: pd.DataFrame) -> pd.DataFrame:
    """steps.parquet holds exactly every step of every logged episode, consistent with episodes.csv."""
    steps = pd.read_parquet(run_dir / rl.STEPS)
    assert list(steps.columns) == list(rl.STEP_COLUMNS)
    assert len(steps) == ep["length"].sum()
    per = steps.groupby("episode")
    assert list(per.size().index) == list(ep["episode"]) and (per.size().to_numpy() == ep["length"].to_numpy()).all()
    assert all((g["t"].to_numpy() == np.arange(len(g))).all() for _, g in per)
    last = steps.loc[per["t"].idxmax()].set_index("episode")
    e = ep.set_index("episode")
    assert (last["termination"] == e["termination"]).all() and (last["step"] == e["end_step"]).all()
    assert (steps[steps["t"] < steps.groupby("episode")["t"].transform("max")]["termination"] == "").all()
    np.testing.assert_allclose(per["speed"].mean().to_numpy(), e["mean_speed"].to_numpy(), rtol=1e-3, atol=1e-3)
    np.testing.assert_allclose(per["reward"].sum().to_numpy(), e["return"].to_numpy(), rtol=1e-4, atol=1e-3)
    crash = last[last["termination"] == "collision"]
    assert crash["crashed"].all() and np.allclose(crash["c_coll"], e.loc[crash.index, "impact_speed"] ** 2, rtol=1e-3, atol=1e-2)
    return steps

