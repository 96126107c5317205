"""Exact resumes: a run with common random numbers, stopped at a checkpoint or killed -9 anywhere after
one, and started again, writes the same logs, byte for byte, as the same run never interrupted (its
episode seeds, exploration noise, replay minibatches and the estimator's dropout masks continue where
they stood; the episodes in flight are replayed, not abandoned)."""

import json
import os
import pickle
import shutil
import signal
import subprocess
import sys
import time
from types import SimpleNamespace

import pandas as pd
import pytest
from helpers import tiny_il

from uarl import config
from uarl.artifacts import Artifact
from uarl.rl import train as rl

LOGS = ("episodes.csv", "collisions.csv", "steps.parquet", "diagnostics.csv", "evaluation.csv")


def _study(checkpoint_every: int, algo: str = "ddpg", crn: bool = True, **algo_options):
    return config.validate({
        "run": {"total_steps": 300, "n_envs": 2, "duration": 8.0, "checkpoint_every": checkpoint_every, "record_every": 2,
                "max_recorded": 4, "seeds": [5], "common_random_numbers": crn, "eval_episodes_per_map": 1,
                "diagnostics_every": 50, **config.EDITION2_NUMERICS["run"]},
        "algo": {"name": algo, "buffer_size": 1000, "learning_starts": 60, "batch_size": 16, "net_arch": [16],
                 "previous_action": True, **config.EDITION2_NUMERICS["algo"], **algo_options},
        "conditions": [{"name": "aware", "l_risk": 0.05, "risk": {"estimator": "mc_dropout", "params": {"N": 4}}}],
        "results": {"compare_to": "aware"}})


@pytest.fixture(scope="module")
def il(tmp_path_factory):
    root = tmp_path_factory.mktemp("il")
    a = Artifact(root=root, name="il", kind="imitation", params={"seed": 0}, behaviour={"il_network": 1})
    a.ensure(lambda d: tiny_il(d, members=1, seed=0) and None)
    return a


def _spec(tmp_path, il, checkpoint_every, algo="ddpg", where="rl", **study):
    P = SimpleNamespace(profile="test", rl=tmp_path / where, require_clean=False)
    return rl.specs(_study(checkpoint_every, algo, **study), P, il)[0]


def _logs(d):
    out = {name: (d / name).read_bytes() for name in LOGS}
    out.update({f"recorded/{f.name}": f.read_bytes() for f in sorted((d / "recorded").glob("*.npz"))})
    return out


def _same(a, b):
    la, lb = _logs(a), _logs(b)
    assert sorted(la) == sorted(lb)
    differ = [k for k in la if la[k] != lb[k]]
    assert not differ, f"differ from the uninterrupted run: {differ}"


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory, il):
    d = tmp_path_factory.mktemp("whole")
    return rl.run(_spec(d, il, 10**6), threads=1)


def _resumed(tmp_path, il, checkpoint_every, stops, algo="ddpg", **study):
    """Stopped (as a kill after its last checkpoint) after each of ``stops`` transitions, then run to the end."""
    spec = _spec(tmp_path, il, checkpoint_every, algo, **study)
    seen = []
    for k in stops:
        rl.run(spec, threads=1, stop_after=k)
        state = json.loads((spec.artifact.staging / rl.CHECKPOINT_DIR / rl.STATE).read_text())
        seen.append(pickle.loads((spec.artifact.staging / rl.CHECKPOINT_DIR / state["resume"]).read_bytes()))
    out = rl.run(spec, threads=1)
    assert spec.artifact.manifest()["resume"] == "exact"
    return out, seen


def test_a_resume_right_after_an_episode_ended_writes_the_uninterrupted_logs(tmp_path, il, uninterrupted):
    ends = pd.read_csv(uninterrupted / "episodes.csv")
    end = int(ends[(ends["env"] == 0) & (ends["end_step"] > 80)]["end_step"].iloc[0])  # a checkpoint there: just reset
    out, seen = _resumed(tmp_path, il, end, [end + 10])
    assert len(seen[0]["envs"][0]["episode"]["actions"]) == 0  # env 0 had just started a new episode
    _same(uninterrupted, out)


def test_resumes_mid_episode_twice_write_the_uninterrupted_logs(tmp_path, il, uninterrupted):
    out, seen = _resumed(tmp_path, il, 46, [56, 50])  # checkpoints at 46, then 92 (a second segment, resumed again)
    assert all(len(e["episode"]["actions"]) > 0 for s in seen for e in s["envs"][:1])  # mid-episode
    _same(uninterrupted, out)


def test_a_run_killed_mid_update_resumes_to_the_uninterrupted_logs(tmp_path, il, uninterrupted):
    spec = _spec(tmp_path, il, 40)
    (tmp_path / "spec.pkl").write_bytes(pickle.dumps(spec))
    code = f"import pickle; from uarl.rl.train import run; run(pickle.load(open({str(tmp_path / 'spec.pkl')!r}, 'rb')), threads=1)"
    proc = subprocess.Popen([sys.executable, "-c", code], start_new_session=True)
    staging, deadline = spec.artifact.staging, time.time() + 240
    state_file = staging / rl.CHECKPOINT_DIR / rl.STATE
    try:
        while time.time() < deadline:  # past the warm-up (updates run every step), some steps after a checkpoint
            if state_file.exists() and json.loads(state_file.read_text())["step"] >= 120:
                prog = json.loads((staging / rl.PROGRESS).read_text())
                if prog["steps"] >= json.loads(state_file.read_text())["step"] + 16:
                    break
            assert proc.poll() is None, "the run ended before it could be killed"
            time.sleep(0.05)
        else:
            pytest.fail("no checkpoint within the time limit")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    out = rl.run(spec, threads=1)
    assert spec.artifact.manifest()["resume"] == "exact"
    _same(uninterrupted, out)


def test_the_logs_do_not_depend_on_where_the_checkpoints_fall(tmp_path, il, uninterrupted):
    _same(uninterrupted, rl.run(_spec(tmp_path, il, 50), threads=1))


def test_sac_resumes_exactly_too(tmp_path, il):
    """SAC draws its actions from torch's global generator: resumed, it continues that stream."""
    whole = rl.run(_spec(tmp_path, il, 10**6, "sac", where="whole"), threads=1)
    out, _ = _resumed(tmp_path, il, 70, [80], "sac")
    _same(whole, out)
    shutil.rmtree(whole)


@pytest.mark.parametrize("crn", [True, False])
def test_correlated_exploration_noise_resumes_exactly(tmp_path, il, crn):
    """``algo.noise_correlation``: each environment's AR(1) state travels with the checkpointed model (from the
    run's own stream with common random numbers, else from numpy's global generator, which the resume restores)."""
    whole = rl.run(_spec(tmp_path, il, 10**6, where="whole", crn=crn, noise_correlation=0.9), threads=1)
    out, _ = _resumed(tmp_path, il, 70, [80], crn=crn, noise_correlation=0.9)
    _same(whole, out)
    plain = pd.read_parquet(rl.run(_spec(tmp_path, il, 10**6, where="white", crn=crn), threads=1) / "steps.parquet")
    steps = pd.read_parquet(whole / "steps.parquet")
    assert not steps["steering"].equals(plain["steering"])  # the option changes the exploration (another run)
