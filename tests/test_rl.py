import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from uarl import rl
from uarl.rl import RLConfig

TINY = dict(total_steps=400, n_envs=2, maps=("oval", "track"), buffer_size=1000, learning_starts=60, batch_size=16,
            net_arch=(16,), cnn_features=16, checkpoint_every=100, record_every=3, max_recorded=5, duration=8.0)


def _check_logs(run_dir: Path, total: int):
    ep = pd.read_csv(run_dir / rl.EPISODES)
    col = pd.read_csv(run_dir / rl.COLLISIONS)
    assert list(ep["episode"]) == list(range(len(ep))), "episodes lost or duplicated"
    assert ep["end_step"].is_monotonic_increasing and ep["end_step"].max() <= total
    crashed = ep[ep["collision"]]
    assert sorted(col["episode"]) == sorted(crashed["episode"]), "collisions and episodes disagree"
    assert col["episode"].is_unique
    return ep, col


def test_killed_run_resumes_from_its_checkpoint_without_losing_or_duplicating_logs(tmp_path):
    cfg = RLConfig(condition="baseline", seed=3, **TINY)
    run_dir = tmp_path / cfg.name
    code = f"import json; from uarl.rl import RLConfig, run; run(RLConfig(**json.loads({json.dumps(json.dumps(asdict(cfg)))})), {str(run_dir)!r}, threads=1)"
    proc = subprocess.Popen([sys.executable, "-c", code], start_new_session=True)
    state_file = run_dir / "checkpoint" / rl.STATE
    deadline = time.time() + 240
    try:
        while time.time() < deadline:  # wait for a checkpoint and some steps past it
            if state_file.exists():
                prog = json.loads((run_dir / rl.PROGRESS).read_text())
                if prog["steps"] >= json.loads(state_file.read_text())["step"] + 60:
                    break
            assert proc.poll() is None, "the run ended before it could be killed"
            time.sleep(0.2)
        else:
            pytest.fail("no checkpoint within the time limit")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    state = json.loads(state_file.read_text())
    assert 0 < state["step"] < cfg.total_steps and not (run_dir / rl.RUN_MANIFEST).exists()
    before = pd.read_csv(run_dir / rl.EPISODES)
    assert len(before) == state["episodes"]
    rl.run(cfg, run_dir, threads=1)  # started again with the same parameters
    manifest = json.loads((run_dir / rl.RUN_MANIFEST).read_text())
    assert manifest["resumed_from"] == state["step"] and manifest["steps"] >= cfg.total_steps
    ep, _ = _check_logs(run_dir, manifest["steps"])
    pd.testing.assert_frame_equal(ep.iloc[: len(before)].reset_index(drop=True), before, check_dtype=False)  # kept as they were
    assert len(ep) > len(before)
    assert all(int(f.stem[3:]) in set(ep["episode"]) for f in (run_dir / "recorded").glob("*.npz"))


def test_uncertainty_aware_run_logs_variance_and_risk(tmp_path):
    import torch

    from uarl.imitation import ILConfig, save_checkpoint
    from uarl.model import ResNet18Dropout

    il = tmp_path / "il.pt"
    save_checkpoint(ResNet18Dropout(0.3, width=8, image_size=64), ILConfig(width=8), il, {"params": {}})
    cfg = RLConfig(condition="uncertainty_aware", seed=0, il_checkpoint=str(il), mc_N=4, l_risk=0.05, **{**TINY, "total_steps": 160})
    rl.run(cfg, tmp_path / cfg.name, threads=1)
    ep, _ = _check_logs(tmp_path / cfg.name, 160)
    assert ep["mean_variance"].notna().all() and (ep["mean_variance"] > 0).all()
    assert (ep["c_risk"] > 0).any()
    recs = rl.load_recordings(tmp_path / cfg.name)
    assert recs and all(len(r["variance"]) == len(r["images"]) and r["images"].shape[1:] == (3, 64, 64) for r in recs)
    assert torch.get_num_threads() >= 1


def test_study_conditions_differ_only_in_condition():
    runs = rl.study(RLConfig(il_checkpoint="x.pt"), seeds=[0, 1])
    assert [r.name for r in runs] == ["baseline_seed0", "baseline_seed1", "uncertainty_aware_seed0", "uncertainty_aware_seed1"]
    a, b = asdict(runs[0]), asdict(runs[2])
    assert {k for k in a if a[k] != b[k]} == {"condition"}
    assert runs[0].coefficients().l_risk == 0 and runs[2].coefficients().l_risk > 0


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"condition": "reckless"}, r"condition='reckless'.*baseline"),
        ({"l_coll": -0.5}, r"l_coll=-0.5"),
        ({"mc_p": 1.0}, r"mc_p=1.0"),
        ({"mc_N": 1}, r"mc_N=1"),
        ({"maps": ("moon",)}, r"maps='moon'"),
        ({"condition": "uncertainty_aware", "l_risk": 0.0}, r"l_risk=0.0"),
    ],
)
def test_bad_rl_config(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RLConfig(**kwargs)


def test_missing_or_mismatched_il_checkpoint_fails_before_training(tmp_path):
    cfg = RLConfig(condition="uncertainty_aware", il_checkpoint=str(tmp_path / "none.pt"))
    with pytest.raises(FileNotFoundError, match="02_imitation"):
        rl.run_all([cfg], tmp_path / "rl")
    assert not (tmp_path / "rl").exists()
    from uarl.imitation import ILConfig, save_checkpoint
    from uarl.model import ResNet18Dropout

    il = tmp_path / "il48.pt"
    save_checkpoint(ResNet18Dropout(0.3, width=8, image_size=48), ILConfig(width=8), il, {"params": {}})
    with pytest.raises(ValueError, match="trained on 48px images, but image_size=64"):
        rl.run_all([RLConfig(condition="uncertainty_aware", il_checkpoint=str(il))], tmp_path / "rl")


def test_random_policy_reference():
    df = rl.random_policy_distance(["oval"], 3, seed=0, duration=10.0)
    assert len(df) == 3 and (df["distance"] >= 0).all()
