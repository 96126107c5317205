import json
import os
import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
from helpers import tiny_il

from uarl import config, pipeline
from uarl.rl import logs
from uarl.rl import competence, fanout
from uarl.rl import train as rl
from uarl.artifacts import Artifact, ArtifactError

TINY = {"run": {"total_steps": 400, "n_envs": 2, "duration": 8.0, "checkpoint_every": 100, "record_every": 3,
                "max_recorded": 5, "seeds": [3], **config.EDITION2_NUMERICS["run"]},
        "algo": {"buffer_size": 1000, "learning_starts": 60, "batch_size": 16, "net_arch": [16], "cnn_features": 16,
                 "encoder": "cnn", "actor_warmup": 0, **config.EDITION2_NUMERICS["algo"]},
        "conditions": [{"name": "baseline"},
                       {"name": "aware", "l_risk": 0.05, "risk": {"estimator": "mc_dropout", "params": {"N": 4}}}]}


def _study(**sections):
    spec = json.loads(json.dumps(TINY))
    for k, v in sections.items():
        spec[k] = {**spec.get(k, {}), **v} if isinstance(v, dict) else v
    return config.validate(spec)


def _paths(tmp_path):
    return SimpleNamespace(profile="test", rl=tmp_path / "rl", require_clean=False)


def _il_artifacts(tmp_path, seed=0):
    """A real IL artifact (tiny members) and a calibration artifact, built like the notebooks do."""
    il = Artifact(root=tmp_path / "il", name="il", kind="imitation", params={"seed": seed}, behaviour={"il_network": 1})
    il.ensure(lambda d: tiny_il(d, members=1, seed=seed) and None)
    cal = Artifact(root=tmp_path / "cal", name="calibration", kind="risk_calibration", params={"seed": seed})
    import shutil

    cal.ensure(lambda d: [shutil.copy(f, d) for f in (il.dir / "calibration").iterdir()])
    return il, cal


def _check_logs(run_dir: Path, total: int):
    ep = pd.read_csv(run_dir / rl.EPISODES)
    col = pd.read_csv(run_dir / rl.COLLISIONS)
    assert list(ep["episode"]) == list(range(len(ep))), "episodes lost or duplicated"
    assert ep["end_step"].is_monotonic_increasing and ep["end_step"].max() <= total
    assert sorted(col["episode"]) == sorted(ep[ep["collision"]]["episode"]), "collisions and episodes disagree"
    return ep, col


def _check_steps(run_dir: Path, ep: pd.DataFrame) -> pd.DataFrame:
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


def test_envs_drive_every_training_map_and_never_the_heldout_map(tmp_path):
    study = _study(run={"n_envs": 4}, conditions=[{"name": "baseline"}])
    spec = rl.specs(study, _paths(tmp_path))[0]
    assert spec.env_maps == ["track", "oval", "track", "oval"]
    assert study.env.heldout_map not in spec.env_maps


def test_killed_run_resumes_from_its_checkpoint_without_losing_or_duplicating_logs(tmp_path):
    study = _study(conditions=[{"name": "baseline"}])
    spec = rl.specs(study, _paths(tmp_path))[0]
    (tmp_path / "spec.pkl").write_bytes(pickle.dumps(spec))
    code = f"import pickle; from uarl.rl.train import run; run(pickle.load(open({str(tmp_path / 'spec.pkl')!r}, 'rb')), threads=1)"
    proc = subprocess.Popen([sys.executable, "-c", code], start_new_session=True)
    staging = spec.artifact.staging
    state_file = staging / rl.CHECKPOINT_DIR / rl.STATE
    deadline = time.time() + 240
    try:
        while time.time() < deadline:  # wait for a checkpoint and some steps past it
            if state_file.exists():
                prog = json.loads((staging / rl.PROGRESS).read_text())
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
    assert 0 < state["step"] < study.run.total_steps and not spec.artifact.dir.exists()
    before = pd.read_csv(staging / rl.EPISODES)
    assert len(before) == state["episodes"]
    out = rl.run(spec, threads=1)  # started again with the same parameters
    assert out == spec.artifact.dir and not staging.exists()
    man = spec.artifact.manifest()
    assert man["resumed_from"] == state["step"] and man["steps"] >= study.run.total_steps
    # the manifest's wall time covers every segment: the one killed (up to its checkpoint) and this one
    assert man["seconds"] == pytest.approx(state["seconds"] + man["segment_seconds"]) and state["seconds"] > 0
    assert man["env_maps"] == ["track", "oval"] and not (out / rl.CHECKPOINT_DIR).exists()
    ep, _ = _check_logs(out, man["steps"])
    pd.testing.assert_frame_equal(ep.iloc[: len(before)].reset_index(drop=True), before, check_dtype=False)
    assert len(ep) > len(before)
    steps = _check_steps(out, ep)  # the step log neither lost nor duplicated a step across the restart
    assert steps["step"].is_monotonic_increasing or steps.groupby("env")["step"].apply(lambda s: s.is_monotonic_increasing).all()


def test_the_readers_mark_the_steps_the_aligned_schedule_scored(tmp_path):
    il, cal = _il_artifacts(tmp_path)
    study = _study(run={"total_steps": 160, "risk_schedule": "aligned"})
    _, aware = rl.specs(study, _paths(tmp_path), il, cal)
    rl.run(aware, threads=1)
    marked = logs.load_steps([aware])
    prev = marked.groupby("episode")["g"].shift()
    held, fresh = ~marked["scored"], marked["scored"] & (marked["t"] > 0)
    assert held.any() and fresh.any()
    assert (marked.loc[held, "g"] == prev[held]).all()  # a step not scored holds the value before
    assert (marked.loc[fresh, "g"] != prev[fresh]).mean() > 0.9  # MC dropout draws anew where it scored
    assert ((marked["step"] // 2) % 2 == 0)[fresh & (marked["termination"] == "")].all()  # on the vector clock
    for r in logs.load_recordings(aware.artifact.dir, 2):
        g, s = r["g"], r["scored"]
        assert s[0] and s[-1] and (g[1:][~s[1:]] == g[:-1][~s[1:]]).all()


def test_a_recording_is_marked_by_the_clock_its_schedule_kept():
    """One reader for every recorded episode (07's Fig. 5 marks included): the aligned schedule's frames by the
    vector env's clock, the episode schedule's by the episode's own."""
    aligned = {"signal": np.zeros(6), "vector_step": np.arange(3, 9)}  # an episode that began at vector step 3
    assert logs.recording_scored(aligned, 2).tolist() == [True, True, False, True, False, True]
    own = {"signal": np.zeros(6)}
    assert logs.recording_scored(own, 2).tolist() == [True, False, True, False, True, True]


def test_risk_run_logs_g_and_signal_and_its_identity_follows_the_il_content(tmp_path):
    study = _study(run={"total_steps": 160})
    il, cal = _il_artifacts(tmp_path)
    base, aware = rl.specs(study, _paths(tmp_path), il, cal)
    rl.run(aware, threads=1)
    ep, _ = _check_logs(aware.artifact.dir, 160)
    assert ep["mean_g"].notna().all() and (ep["mean_g"] > 0).all() and (ep["c_risk"] > 0).any()
    steps = _check_steps(aware.artifact.dir, ep)
    assert steps["g"].notna().all() and (steps["signal"] > 0).all()
    np.testing.assert_allclose(steps["c_risk"], steps["speed"] ** 2 * steps["g"], rtol=1e-3, atol=1e-4)
    # risk_every = 2: the reader marks the scored steps; the others hold the value of the step before
    marked = logs.load_steps([aware])
    assert aware.study.run.risk_every == 2 and marked["scored"].any() and not marked["scored"].all()
    prev = marked.groupby("episode")["g"].shift()
    held = ~marked["scored"]
    assert (marked.loc[held, "g"] == prev[held]).all() and (marked.loc[marked["t"] == 0, "scored"]).all()
    assert all(r["scored"][-1] and r["scored"][0] for r in logs.load_recordings(aware.artifact.dir, 2))
    assert aware.artifact.manifest()["inputs"] == {"imitation": pipeline.input_identity(il)}
    recs = logs.load_recordings(aware.artifact.dir)
    assert recs and all(len(r["signal"]) == len(r["images"]) and r["images"].shape[1:] == (3, 64, 64) for r in recs)
    # another IL network (retrained): the aware run is another identity; the baseline is not
    il2, cal2 = _il_artifacts(tmp_path / "other", seed=1)
    base2, aware2 = rl.specs(study, _paths(tmp_path), il2, cal2)
    assert aware2.artifact.key != aware.artifact.key and not aware2.artifact.is_valid()
    assert base2.artifact.key == base.artifact.key


def test_logs_are_read_for_exactly_the_named_runs(tmp_path):
    short = _study(conditions=[{"name": "baseline"}], run={"total_steps": 100})
    leftover = _study(conditions=[{"name": "baseline"}], run={"total_steps": 120})
    P = _paths(tmp_path)
    [s_short] = rl.specs(short, P)
    [s_left] = rl.specs(leftover, P)
    rl.run(s_left, threads=1)  # a leftover of other parameters
    with pytest.raises(ArtifactError, match=r"runs \['baseline_seed3'\] are missing"):
        logs.load_logs([s_short])
    rl.run(s_short, threads=1)
    assert s_left.artifact.is_valid() and s_short.artifact.is_valid()  # nothing of another identity deleted
    ep, _ = logs.load_logs([s_short])
    assert ep["end_step"].max() <= 100


def test_a_second_writer_of_the_same_run_fails_clearly(tmp_path):
    [spec] = rl.specs(_study(conditions=[{"name": "baseline"}]), _paths(tmp_path))
    with spec.artifact.lock():
        with pytest.raises(ArtifactError, match=r"being written by another process \(pid \d+\)"):
            rl.run(spec, threads=1)


def test_killing_the_parent_leaves_no_worker_behind(tmp_path):
    study = _study(conditions=[{"name": "baseline"}], run={"total_steps": 20_000})
    [spec] = rl.specs(study, _paths(tmp_path))
    (tmp_path / "spec.pkl").write_bytes(pickle.dumps(spec))
    code = (f"import pickle; from uarl.rl.fanout import run_all; "
            f"run_all([pickle.load(open({str(tmp_path / 'spec.pkl')!r}, 'rb'))], workers=1, progress=False)")
    parent = subprocess.Popen([sys.executable, "-c", code])
    progress = spec.artifact.staging / rl.PROGRESS
    deadline = time.time() + 240
    while not progress.exists():
        assert time.time() < deadline and parent.poll() is None
        time.sleep(0.2)
    worker = json.loads(progress.read_text())["pid"]
    parent.kill()
    parent.wait()
    deadline = time.time() + 30
    while time.time() < deadline:
        try:
            state = Path(f"/proc/{worker}/stat").read_text().split()[2]
        except FileNotFoundError:
            break
        if state == "Z":
            break
        time.sleep(0.2)
    else:
        os.kill(worker, signal.SIGKILL)
        pytest.fail(f"worker {worker} outlived its parent")


def test_missing_il_artifact_fails_before_training(tmp_path):
    il = Artifact(root=tmp_path / "il", name="il", kind="imitation", params={})
    with pytest.raises(ArtifactError, match="no imitation artifact"):
        rl.specs(_study(), _paths(tmp_path), il, il)
    assert not (tmp_path / "rl").exists()


def test_il_features_runs_see_the_frozen_il_features_and_still_record_camera_frames(tmp_path):
    study = _study(algo={"encoder": "il_features", "actor_warmup": 20}, run={"total_steps": 200, "diagnostics_every": 40})
    il, cal = _il_artifacts(tmp_path)
    base, aware = rl.specs(study, _paths(tmp_path), il, cal)
    rl.run(base, threads=1)
    man = base.artifact.manifest()
    assert man["inputs"] == {"imitation": pipeline.input_identity(il)}  # the baseline reads the IL network too
    assert man["cpu_ms_per_transition"] > 0
    from stable_baselines3 import DDPG

    model = DDPG.load(base.artifact.path("final_model.zip"), device="cpu")
    assert set(model.observation_space.spaces) == {"features", "speed"}
    assert model.observation_space["features"].shape == (64,)  # 8 x width 8 of the tiny IL network
    recs = logs.load_recordings(base.artifact.dir)
    assert recs and all(r["images"].shape[1:] == (3, 64, 64) and r["images"].std() > 0 for r in recs)
    diag = pd.read_csv(base.artifact.path(rl.DIAGNOSTICS))
    assert list(diag["step"]) == [40, 80, 120, 160, 200]
    after = diag[diag["step"] > study.algo.learning_starts]
    assert np.isfinite(after["q_mean"]).all() and (after["updates"] > 0).all()
    assert ((diag["exec_brake_frac"] >= 0) & (diag["exec_brake_frac"] <= 1)).all()
    # another IL network: the baseline is another identity too (it sees that network's features)
    il2, cal2 = _il_artifacts(tmp_path / "other", seed=1)
    assert rl.specs(study, _paths(tmp_path), il2, cal2)[0].artifact.key != base.artifact.key


def test_the_compiled_encoder_gives_the_eager_features_and_is_another_run(tmp_path):
    """``algo.encoder_compile`` (a make bench candidate): the same features up to float rounding, and, being
    other numerics, another identity; off, the identity is the one runs had before the option existed."""
    from uarl.rl.encoder import ILFeatures

    il, cal = _il_artifacts(tmp_path)
    imgs = (np.random.default_rng(0).random((2, 3, 64, 64)) * 255).astype(np.uint8)
    eager, compiled = ILFeatures(il.dir, "cpu"), ILFeatures(il.dir, "cpu", compile=True)
    a, b = eager(imgs), compiled(imgs)
    assert a.shape == b.shape == (2, 64) and np.allclose(a, b, rtol=1e-4, atol=1e-5) and a.std() > 0
    assert np.allclose(compiled(imgs[:1]), a[:1], rtol=1e-4, atol=1e-5)  # another batch size: compiled again
    study = _study(algo={"encoder": "il_features"})
    on = _study(algo={"encoder": "il_features", "encoder_compile": True})
    s0, s1 = rl.specs(study, _paths(tmp_path), il, cal)[0], rl.specs(on, _paths(tmp_path), il, cal)[0]
    assert s0.artifact.key != s1.artifact.key and "encoder_compile" not in json.dumps(s0.artifact.params)
    assert rl.make_encoder(s1).compiled and not rl.make_encoder(s0).compiled


def test_the_bf16_encoder_is_close_to_float32_and_is_another_run(tmp_path):
    """``algo.encoder_dtype: bfloat16`` (a make bench candidate): BatchNorm folded, bf16 convolutions; float32
    features within bf16's rounding of float32's, another identity; float32 leaves the identity as it was.
    Refused beside the CNN encoder (nothing to run in bf16 there)."""
    from uarl.rl.encoder import ILFeatures

    il, cal = _il_artifacts(tmp_path)
    imgs = (np.random.default_rng(0).random((2, 3, 64, 64)) * 255).astype(np.uint8)
    a, b = ILFeatures(il.dir, "cpu")(imgs), ILFeatures(il.dir, "cpu", dtype="bfloat16")(imgs)
    assert b.dtype == np.float32 and b.shape == a.shape and not np.array_equal(a, b)
    assert np.linalg.norm(b - a) / np.linalg.norm(a) < 0.03
    study = _study(algo={"encoder": "il_features"})
    s0 = rl.specs(study, _paths(tmp_path), il, cal)[0]
    s1 = rl.specs(_study(algo={"encoder": "il_features", "encoder_dtype": "bfloat16"}), _paths(tmp_path), il, cal)[0]
    s2 = rl.specs(_study(algo={"encoder": "il_features", "encoder_dtype": "float32"}), _paths(tmp_path), il, cal)[0]
    assert s0.artifact.key != s1.artifact.key and s2.artifact.key == s0.artifact.key
    assert "encoder_dtype" not in json.dumps(s0.artifact.params) and str(rl.make_encoder(s1).dtype) == "torch.bfloat16"
    with pytest.raises(Exception, match="encoder_dtype='bfloat16' is an option of encoder 'il_features' only"):
        _study(algo={"encoder": "cnn", "encoder_dtype": "bfloat16"})
    with pytest.raises(Exception, match="encoder_dtype"):
        _study(algo={"encoder": "il_features", "encoder_dtype": "float16"})


def test_the_default_numerics_train_evaluate_and_log_their_risk_end_to_end(tmp_path):
    """The defaults' agent since issue 18 (bf16 encoder, aligned schedule, mc_dropout_fast; compile is tested
    above and in test_bench) through a whole run: training, the risk term on the scored steps, the final policy's
    evaluation."""
    study = _study(run={"total_steps": 160, "risk_schedule": "aligned", "common_random_numbers": True,
                        "eval_episodes_per_map": 1},
                   algo={"encoder": "il_features", "encoder_dtype": "bfloat16"},
                   conditions=[{"name": "baseline"},
                               {"name": "aware", "l_risk": 0.05, "risk": {"estimator": "mc_dropout_fast", "params": {"N": 4}}}])
    il, cal = _il_artifacts(tmp_path)
    _, aware = rl.specs(study, _paths(tmp_path), il, cal)
    rl.run(aware, threads=1)
    ep, _ = _check_logs(aware.artifact.dir, 160)
    steps = _check_steps(aware.artifact.dir, ep)
    assert (steps["signal"] > 0).all() and (steps["g"] > 0).all()
    np.testing.assert_allclose(steps["c_risk"], steps["speed"] ** 2 * steps["g"], rtol=1e-3, atol=1e-4)
    marked = logs.load_steps([aware])
    assert marked["scored"].any() and not marked["scored"].all()  # every 2nd vector step, both envs together
    ev = pd.read_csv(aware.artifact.path(rl.EVALUATION))
    assert len(ev) == len({*study.env.train_maps, study.env.heldout_map}) and (ev["distance"] > 0).all()
    params = aware.artifact.params
    assert params["ddpg"]["encoder_dtype"] == "bfloat16" and params["condition"]["risk"]["estimator"] == "mc_dropout_fast"


def test_il_features_without_the_il_artifact_fails_naming_the_encoder(tmp_path):
    with pytest.raises(ValueError, match="algo.encoder='il_features' needs the imitation artifact"):
        rl.specs(_study(algo={"encoder": "il_features"}, conditions=[{"name": "baseline"}]), _paths(tmp_path))


def test_ray_backend_gives_the_same_logs_as_the_local_pool(tmp_path):
    study = _study(run={"total_steps": 120})
    il, cal = _il_artifacts(tmp_path)
    local = rl.specs(study, _paths(tmp_path / "local"), il, cal)
    remote = rl.specs(study, _paths(tmp_path / "ray"), il, cal)
    fanout.run_all(local, workers=2, progress=False)
    from ray.cluster_utils import Cluster

    other = Cluster(initialize_head=True, connect=False, head_node_args={"num_cpus": 1})  # someone else's Ray here
    try:  # no address: a local instance of its own, not the one that happens to run (Ray's default joins it)
        out = fanout.run_all(remote, progress=False, backend="ray")
    finally:
        other.shutdown()
    assert [p.name for p in out] == [r.artifact.dir.name for r in local]  # same identities
    for a, b in zip(local, remote):
        for f in (rl.EPISODES, rl.COLLISIONS):
            pd.testing.assert_frame_equal(pd.read_csv(a.artifact.path(f)), pd.read_csv(b.artifact.path(f)))
    with pytest.raises(ValueError, match="backend='dask'"):
        fanout.run_all(local, backend="dask")


def test_a_killed_ray_task_is_retried_and_resumes_from_its_checkpoint(tmp_path):
    import threading

    study = _study(conditions=[{"name": "baseline"}], run={"total_steps": 400, "checkpoint_every": 100})
    [spec] = rl.specs(study, _paths(tmp_path))
    staging, killed, config, seen = spec.artifact.staging, [], {}, []

    def killer():
        import ray

        state_file = staging / rl.CHECKPOINT_DIR / rl.STATE
        deadline = time.time() + 240
        while time.time() < deadline and not killed:
            try:
                if not config and ray.is_initialized():  # the local instance this run started
                    config.update(ray._private.worker._global_node._ray_params._system_config)
                prog = json.loads((staging / rl.PROGRESS).read_text())
                if state_file.exists() and prog["steps"] >= json.loads(state_file.read_text())["step"] + 40:
                    os.kill(prog["pid"], signal.SIGKILL)
                    killed.append(prog["pid"])
            except (FileNotFoundError, json.JSONDecodeError, ProcessLookupError):
                pass
            except Exception as e:  # noqa: BLE001 -- a dead killer thread must say why in the assertion below
                seen.append(repr(e))
            time.sleep(0.1)

    t = threading.Thread(target=killer)
    t.start()
    try:
        [out] = fanout.run_all([spec], progress=False, backend="ray")
    finally:
        killed.append(None)
        t.join()
    man = spec.artifact.manifest()
    assert killed[0] is not None, f"the run was never killed (killer errors: {seen[-3:]})"
    assert man["resumed_from"] is not None and man["resumed_from"] > 0
    _check_logs(out, man["steps"])
    # its node health check relaxed: a busy machine must not declare its own raylet dead
    assert {k: config.get(k) for k in fanout.LOCAL_RAY_SYSTEM_CONFIG} == fanout.LOCAL_RAY_SYSTEM_CONFIG


def test_random_policy_reference():
    df = competence.random_policy_distance(["oval"], 3, seed=0, duration=10.0)
    assert len(df) == 3 and (df["distance"] >= 0).all()


def test_compare_table_of_finished_runs_at_equal_transitions(tmp_path):
    from uarl.analysis import compare

    a = _study(conditions=[{"name": "baseline"}], run={"total_steps": 120, "seeds": [0, 1], "duration": 2.0})
    b = _study(conditions=[{"name": "baseline"}], run={"total_steps": 100, "seeds": [0], "duration": 2.0})
    runs_a, [run_b] = rl.specs(a, _paths(tmp_path)), rl.specs(b, _paths(tmp_path / "b"))
    for r in runs_a + [run_b]:
        rl.run(r, threads=1)
    last = [pd.read_csv(r.artifact.path(rl.EPISODES)).query("end_step > 108")["distance"].mean() for r in runs_a]
    ref = np.nanmax(last) / 3.0  # the better run passes the 3x bar exactly, the other only if as good
    per, summary = compare.table({"a": [r.artifact.dir for r in runs_a]}, random_distance=ref)
    assert list(per["seed"]) == [0, 1] and summary.loc["a", "seeds"] == 2
    assert np.allclose(per["last_tenth_distance"], last, equal_nan=True)  # NaN: no episode ended there
    assert summary.loc["a", "learned_to_drive"] == sum(d >= 3 * ref - 1e-9 for d in last) >= 1
    assert (per["cpu_ms_per_transition"] > 0).all()
    _, none = compare.table({"a": [r.artifact.dir for r in runs_a]}, random_distance=1e6)
    assert none.loc["a", "learned_to_drive"] == 0
    with pytest.raises(ValueError, match="equal transitions"):
        compare.table({"a": [runs_a[0].artifact.dir], "b": [run_b.artifact.dir]}, random_distance=1.0)
    (runs_a[0].artifact.dir / rl.EPISODES).write_text("corrupt\n")
    with pytest.raises(ArtifactError, match="does not match the manifest"):
        compare.table({"a": [runs_a[0].artifact.dir]}, random_distance=1.0)


def test_seeds_are_paired_across_conditions_during_the_warm_up(tmp_path):
    """Seed k gives every condition the same warm-up actions, traffic and starts: up to
    learning_starts the trajectories of a baseline and a risk-penalised run are identical
    (only their rewards differ), whatever the estimator consumes of torch's random stream."""
    study = _study(run={"total_steps": 200}, algo={"learning_starts": 120},
                   conditions=[{"name": "baseline"}, {"name": "aware", "l_risk": 0.05, "risk": {"estimator": "mc_dropout", "params": {"N": 4}}},
                               {"name": "constant", "l_risk": 0.05, "risk": {"estimator": "constant"}}])
    il, cal = _il_artifacts(tmp_path)
    runs = rl.specs(study, _paths(tmp_path), il, cal)
    for r in runs:
        rl.run(r, threads=1)
    steps = logs.load_steps(runs)
    warm = steps[steps["step"] <= 120]
    cols = ["step", "env", "t", "speed", "throttle", "steering", "distance", "gap", "lateral_offset"]
    by = {c: warm[warm["condition"] == c][cols].reset_index(drop=True) for c in ("baseline", "aware", "constant")}
    assert len(by["baseline"]) > 100
    pd.testing.assert_frame_equal(by["baseline"], by["aware"])
    pd.testing.assert_frame_equal(by["baseline"], by["constant"])
    rewards = {c: warm[warm["condition"] == c]["reward"].to_numpy() for c in by}
    assert not np.allclose(rewards["baseline"], rewards["aware"])  # the penalty is there, the driving is the same


def test_a_committed_record_stands_in_for_its_run_and_only_for_it(tmp_path):
    from uarl import records

    P = SimpleNamespace(profile="test", rl=tmp_path / "rl", records=tmp_path / "results" / "runs", require_clean=False)
    study = _study(conditions=[{"name": "baseline"}], run={"total_steps": 100})
    [spec] = rl.specs(study, P)
    assert records.source(spec) is None and not records.is_recorded(spec)
    with pytest.raises(ArtifactError, match="no ddpg_run artifact"):
        records.export(spec)
    rl.run(spec, threads=1)
    ep_built, _ = logs.load_logs([spec])
    d = records.export(spec)
    assert sorted(f.name for f in d.iterdir()) == sorted(records.RECORD_FILES)  # no model, checkpoint or frames
    # built and recorded: the logs read are the record's (a run retrained elsewhere only for its model keeps them)
    assert spec.artifact.is_valid() and records.source(spec) == d
    import shutil

    shutil.rmtree(spec.artifact.dir)  # a fresh machine: only the committed record is there
    assert records.source(spec) == d
    ep, _ = logs.load_logs([spec])
    pd.testing.assert_frame_equal(ep, ep_built)
    assert len(logs.load_steps([spec])) == ep["length"].sum()
    # another identity (other parameters) does not take this record
    [other] = rl.specs(_study(conditions=[{"name": "baseline"}], run={"total_steps": 120}), P)
    assert other.artifact.dir.name != spec.artifact.dir.name and records.source(other) is None
    # a changed log is not silently used
    (d / rl.EPISODES).write_text((d / rl.EPISODES).read_text().replace(",collision,", ",time,", 1) + "\n")
    assert records.source(spec) is None
    with pytest.raises(ArtifactError, match=r"runs \['baseline_seed3'\] are missing.*no record under"):
        logs.load_logs([spec])


def test_runs_are_found_from_their_records_alone_by_their_identity(tmp_path):
    """A fresh clone has no IL artifact to hash: a record is taken when the key computed from this
    study's parameters and code and the inputs the record names equals the record's key."""
    import shutil

    from uarl import records

    P = SimpleNamespace(profile="test", rl=tmp_path / "rl", records=tmp_path / "results" / "runs", require_clean=False)
    study = _study(run={"total_steps": 100, "seeds": [3, 4]},
                   conditions=[{"name": "baseline"}, {"name": "constant", "l_risk": 0.05, "risk": {"estimator": "constant"}}])
    il, cal = _il_artifacts(tmp_path)
    runs = rl.specs(study, P, il, cal)
    for r in runs:
        rl.run(r, threads=1)
        records.export(r)
    for r in runs:
        shutil.rmtree(r.artifact.dir)
    found = records.recorded_specs(study, P)
    assert [f.artifact.key for f in found] == [r.artifact.key for r in runs]
    assert [(f.condition.name, f.seed) for f in found] == [(r.condition.name, r.seed) for r in runs]
    pd.testing.assert_frame_equal(logs.load_logs(found)[0], logs.load_logs(runs)[0])
    # other parameters (a longer run) match no record: a clear error naming the runs
    longer = _study(run={"total_steps": 120, "seeds": [3, 4]}, conditions=[{"name": "baseline"}])
    with pytest.raises(ArtifactError, match=r"no committed record .* \['baseline_seed3', 'baseline_seed4'\]"):
        records.recorded_specs(longer, P)
    # a study in progress: the runs recorded so far; more seeds than recorded are left out, not an error ...
    more = _study(run={"total_steps": 100, "seeds": [3, 4, 5]}, conditions=study.model_dump()["conditions"])
    assert [(f.condition.name, f.seed) for f in records.some_recorded_specs(more, P)] == [(r.condition.name, r.seed) for r in runs]
    assert records.some_recorded_specs(longer, P) == []
    (records.record_dir(runs[1]) / rl.EPISODES).write_text("corrupt\n")  # ... but a record that does not verify is
    with pytest.raises(ArtifactError, match="episodes.csv"):
        records.some_recorded_specs(more, P)


def test_train_and_record_records_every_finished_run_and_skips_recorded_ones(tmp_path):
    from uarl import records

    P = SimpleNamespace(profile="test", rl=tmp_path / "rl", records=tmp_path / "results" / "runs", require_clean=False)
    runs = rl.specs(_study(conditions=[{"name": "baseline"}], run={"total_steps": 80, "seeds": [3, 4]}), P)
    fanout.train_and_record(runs, runs, poll_s=0.2, workers=2, progress=False)
    assert all(records.is_recorded(r) for r in runs)
    import shutil

    shutil.rmtree(runs[0].artifact.dir)
    assert records.plan(runs) == []  # recorded: nothing to train
    assert records.plan(runs, need_models=runs[:1]) == runs[:1]  # unless a later notebook drives its model
    # a run with no record goes before one retrained only for its model, whatever their seeds
    later = rl.specs(_study(conditions=[{"name": "baseline"}], run={"total_steps": 80, "seeds": [5]}), P)
    assert records.plan(runs + later, need_models=runs[:1]) == later + runs[:1]


def test_a_run_identifies_the_il_networks_by_their_weights_not_their_file_bytes(tmp_path):
    """Retraining the IL networks on another machine gives bit-identical weights in files with other
    bytes (torch.save archives carry the temporary file's name; histories hold wall times): the runs
    keep their identity, so committed records stay valid. Other weights: another identity."""
    def il_artifact(root, seed=0, seconds=1.0):
        a = Artifact(root=root, name="il", kind="imitation", params={"seed": 0}, behaviour={"il_network": 1})

        def make(d):
            tiny_il(d, members=1, seed=seed)
            (d / "history_0.csv").write_text(f"epoch,seconds\n1,{seconds}\n")

        a.ensure(make)
        return a

    a, b = il_artifact(tmp_path / "a"), il_artifact(tmp_path / "b", seconds=2.5)
    c = il_artifact(tmp_path / "c", seed=1)
    assert a.content_hash != b.content_hash  # other bytes ...
    assert pipeline.input_identity(a) == pipeline.input_identity(b)  # ... the same networks
    assert pipeline.input_identity(c) != pipeline.input_identity(a)  # other weights
    study = _study(conditions=[{"name": "baseline"}], algo={"encoder": "il_features"})
    [ra] = rl.specs(study, _paths(tmp_path / "ra"), a, None)
    [rb] = rl.specs(study, _paths(tmp_path / "rb"), b, None)
    [rc] = rl.specs(study, _paths(tmp_path / "rc"), c, None)
    assert ra.artifact.key == rb.artifact.key != rc.artifact.key


def test_records_only_readers_take_the_inputs_the_study_names_never_the_newest(tmp_path):
    """An experiment with another IL network (-p il.dropout 0.25) records its runs beside the study's:
    the unchanged study still reads exactly its own records (the experiment's are ignored and
    counted), and the experiment reads its own."""
    import shutil

    from uarl import records

    P = SimpleNamespace(profile="test", rl=tmp_path / "rl", records=tmp_path / "results" / "runs", require_clean=False)
    conditions = [{"name": "baseline"}, {"name": "aware", "l_risk": 0.05, "risk": {"estimator": "mc_dropout", "params": {"N": 4}}}]
    study = _study(run={"total_steps": 80, "seeds": [3]}, algo={"encoder": "il_features"}, conditions=conditions)
    experiment = _study(run={"total_steps": 80, "seeds": [3]}, algo={"encoder": "il_features"}, conditions=conditions,
                        il={"dropout": 0.25})
    made = {}
    for name, s, seed in (("study", study, 0), ("experiment", experiment, 1)):  # the experiment's records are newer
        il, cal = _il_artifacts(tmp_path / name, seed=seed)
        made[name] = rl.specs(s, P, il, cal)
        for r in made[name]:
            rl.run(r, threads=1)
            records.export(r)
            shutil.rmtree(r.artifact.dir)
    said = []
    found = records.recorded_specs(study, P, say=said.append)
    assert [f.artifact.key for f in found] == [r.artifact.key for r in made["study"]]
    assert said and "ignored 2 record(s)" in said[0]
    assert [f.artifact.key for f in records.recorded_specs(experiment, P, say=said.append)] == \
        [r.artifact.key for r in made["experiment"]]
    # a study whose upstream parameters never recorded a run: refused by name, nothing guessed
    with pytest.raises(ArtifactError, match=r"inputs\.json names no inputs for this study's data, IL and calibration"):
        records.recorded_specs(_study(run={"total_steps": 80, "seeds": [3]}, algo={"encoder": "il_features"},
                                      conditions=conditions, il={"dropout": 0.2}), P)


def _ray_processes(session: str | None = None) -> list:
    import psutil

    out = []
    for p in psutil.process_iter(["cmdline", "name"]):
        cmd = " ".join(p.info["cmdline"] or [])
        if ("ray::" in cmd or "raylet" in cmd or "gcs_server" in cmd or "dashboard/agent" in cmd
                or "runtime_env/agent" in cmd) and (session is None or session in cmd or "ray::" in cmd):
            out.append(p)
    return out


def test_a_kill_9_of_the_driver_leaves_no_ray_process_behind(tmp_path):
    import psutil

    before = {p.pid for p in _ray_processes()}
    study = _study(conditions=[{"name": "baseline"}], run={"total_steps": 20_000})
    [spec] = rl.specs(study, _paths(tmp_path))
    (tmp_path / "spec.pkl").write_bytes(pickle.dumps(spec))
    code = (f"import pickle; from uarl.rl.fanout import run_all; "
            f"run_all([pickle.load(open({str(tmp_path / 'spec.pkl')!r}, 'rb'))], progress=False, backend='ray')")
    driver = subprocess.Popen([sys.executable, "-c", code], start_new_session=True)
    progress = spec.artifact.staging / rl.PROGRESS
    deadline = time.time() + 240
    while not progress.exists():  # the Ray task is training
        assert time.time() < deadline and driver.poll() is None
        time.sleep(0.5)
    started = [p for p in _ray_processes() if p.pid not in before]
    assert any("raylet" in " ".join(p.cmdline()) for p in started), "no Ray daemon to check"
    driver.kill()
    driver.wait()
    deadline = time.time() + 30
    while time.time() < deadline:
        alive = [p for p in started if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]
        if not alive:
            break
        time.sleep(0.5)
    else:
        names = [" ".join(p.cmdline())[:60] for p in alive]
        for p in alive:
            p.kill()
        pytest.fail(f"{len(alive)} Ray processes outlived the driver: {names}")


def test_committed_upstream_artifacts_stand_in_for_another_machines_rebuild(tmp_path):
    """The IL networks and calibration the runs read are committed beside the records; a machine whose
    dataset (and so IL key) differs reads them, its runs keep their keys, and a corrupt copy is refused."""
    import shutil

    from uarl import records, stages

    study = _study(run={"total_steps": 80, "seeds": [3]}, algo={"encoder": "il_features"},
                   conditions=[{"name": "baseline"}, {"name": "constant", "l_risk": 0.05, "risk": {"estimator": "constant"}}])
    P = SimpleNamespace(profile="test", rl=tmp_path / "rl", records=tmp_path / "results" / "runs", require_clean=False,
                        data=tmp_path / "data", imitation=tmp_path / "il", calibration=tmp_path / "cal")

    def dataset(content: bytes) -> Artifact:
        a = Artifact(root=tmp_path / f"data-{content.decode()}", name="demos", kind="dataset", params={"c": content.decode()})
        a.ensure(lambda d: (d / "demos.npz").write_bytes(content))
        return a

    data_a = dataset(b"machine-a")
    il = pipeline.imitation(study, P, data_a)
    il.ensure(lambda d: tiny_il(d, members=1) and None)
    cal = pipeline.calibration(study, P, data_a, il)
    cal.ensure(lambda d: [shutil.copy(f, d) for f in (il.dir / "calibration").iterdir()])
    runs_a = rl.specs(study, P, il, cal)
    records.publish_upstream(study, P.records, il, cal)
    # machine B: its own dataset (other content), no IL networks or calibration built
    S = object.__new__(stages.Stages)
    S.study, S.P = study, P
    S.__dict__["dataset"] = dataset(b"machine-b")
    shutil.rmtree(il.dir)
    shutil.rmtree(cal.dir)
    assert S.il.root == records.upstream_root(P.records) and S.il.is_valid() and S.calib.is_valid()
    runs_b = pipeline.specs(study, P, S.il, S.calib)
    assert [r.artifact.key for r in runs_b] == [r.artifact.key for r in runs_a]  # machine A's records are this machine's
    assert records.committed_upstream(_study(algo={"encoder": "il_features"}, il={"dropout": 0.25}), P.records, "imitation") is None
    # another profile with the same upstream key (its own records folder, no upstream of its own) reads these
    other = tmp_path / "sac" / "runs"
    assert records.committed_upstream(study, other, "imitation").dir == S.il.dir
    assert records.committed_upstream(_study(algo={"encoder": "il_features"}, il={"dropout": 0.25}), other, "imitation") is None
    member = next(records.upstream_root(P.records).glob("il-*/member_0.pt"))
    member.write_bytes(member.read_bytes()[:-10] + b"0123456789")
    with pytest.raises(ArtifactError, match=r"member_0\.pt: content differs"):
        records.committed_upstream(study, P.records, "imitation")


def test_paired_runs_meet_the_same_scene_episode_by_episode(tmp_path):
    """Common random numbers, as they are: episode k of env i starts from the same scene in the
    baseline and a risk condition of one seed, after learning_starts too (the env's generator is
    drawn only at a reset), even though the two policies and their episode lengths differ."""
    il, cal = _il_artifacts(tmp_path)
    conditions = [{"name": "baseline"}, {"name": "constant", "l_risk": 0.5, "risk": {"estimator": "constant"}}]
    study = _study(algo={"encoder": "il_features", "learning_starts": 40}, run={"total_steps": 240}, conditions=conditions)
    first, actions = {}, {}
    for spec in rl.specs(study, _paths(tmp_path), il, cal):
        d = rl.run(spec, threads=1)
        ep = pd.read_csv(d / rl.EPISODES)
        steps = pd.read_parquet(d / rl.STEPS)
        actions[spec.condition.name] = steps.set_index(["step", "env"])["throttle"]
        f = steps[steps["t"] == 0].merge(ep[["episode", "env", "length"]], on="episode", suffixes=("", "_ep"))
        f["k"] = f.groupby("env").cumcount()
        first[spec.condition.name] = f.set_index(["env", "k"])
    both = first["baseline"].index.intersection(first["constant"].index)
    assert len(both) >= 8
    a, b = first["baseline"].loc[both], first["constant"].loc[both]
    common = actions["baseline"].index.intersection(actions["constant"].index)
    assert (actions["baseline"].loc[common] != actions["constant"].loc[common]).any()  # the runs differ ...
    # ... yet every episode starts alike (speed drawn in [3, 6] m/s), up to the first action of two policies
    np.testing.assert_allclose(a["speed"], b["speed"], atol=0.1)


def test_runs_on_a_multi_node_ray_cluster_survive_the_loss_of_a_node(tmp_path):
    """A real two-node Ray cluster on this machine (ray.cluster_utils.Cluster): the runs land on both
    nodes; the node of one is removed after its first checkpoint; its task is retried on the other
    node and resumes from the checkpoint, its logs neither lost nor duplicated."""
    import threading

    import psutil
    import ray
    from ray.cluster_utils import Cluster

    study = _study(conditions=[{"name": "baseline"}], run={"total_steps": 600, "checkpoint_every": 100, "seeds": [3, 4]})
    runs = rl.specs(study, _paths(tmp_path))
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    second = cluster.add_node(num_cpus=1)
    removed = []

    def on_second(pid: int) -> bool:
        raylet = second.all_processes["raylet"][0].process.pid
        try:
            return any(p.pid == raylet for p in psutil.Process(pid).parents())
        except psutil.NoSuchProcess:
            return False

    def remover():
        deadline = time.time() + 240
        while time.time() < deadline and not removed:
            for r in runs:
                st = r.artifact.staging
                try:
                    prog = json.loads((st / rl.PROGRESS).read_text())
                    state = json.loads((st / rl.CHECKPOINT_DIR / rl.STATE).read_text())
                except (FileNotFoundError, json.JSONDecodeError):
                    continue
                if prog["steps"] >= state["step"] + 40 and on_second(prog["pid"]):
                    cluster.remove_node(second, allow_graceful=False)
                    removed.append(r.artifact.dir.name)
                    return
            time.sleep(0.1)

    t = threading.Thread(target=remover)
    t.start()
    try:
        out = fanout.run_all(runs, progress=False, backend="ray", address=cluster.address)
    finally:
        removed.append(None)
        t.join()
        ray.shutdown()
        cluster.shutdown()
    assert removed[0] is not None, "no run was seen on the second node after a checkpoint"
    victim = next(r for r in runs if r.artifact.dir.name == removed[0])
    man = victim.artifact.manifest()
    assert man["resumed_from"] is not None and man["resumed_from"] > 0  # retried, from its checkpoint
    for r, d in zip(runs, out):
        _check_logs(d, r.artifact.manifest()["steps"])
        _check_steps(d, pd.read_csv(d / rl.EPISODES))
    assert fanout.RAY_NODES[victim.artifact.dir.name] != second.unique_id  # finished on the node that remained


# --------------------------------------------------------------------------------------
# Common random numbers (run.common_random_numbers, uarl.rl.crn)
# --------------------------------------------------------------------------------------
def test_episode_seeds_make_an_episode_the_same_whenever_it_starts():
    from uarl.rl import crn
    from uarl.scenario.sim import make_env

    seeds = {crn.episode_seed(s, i, k) for s in (0, 1) for i in (0, 1) for k in range(50)}
    assert len(seeds) == 200  # distinct per run seed, env and episode
    a, b = (crn.EpisodeSeeds(make_env("track", 32, duration=5.0), seed=7, env_index=1) for _ in range(2))
    a.reset(seed=123), b.reset(seed=456)  # the caller's seed is overridden
    for env, n in ((a, 3), (b, 17)):  # episode 0 ends at different steps in the two runs
        for _ in range(n):
            env.step(env.action_space.sample())
    (oa, ia), (ob, ib) = a.reset(), b.reset()
    assert ia["episode_seed"] == ib["episode_seed"] == crn.episode_seed(7, 1, 1)
    np.testing.assert_array_equal(oa["image"], ob["image"])
    assert oa["image"].std() > 0  # not a blank frame
    other = crn.EpisodeSeeds(make_env("track", 32, duration=5.0), seed=8, env_index=1, start=1)
    assert not np.array_equal(other.reset()[0]["image"], oa["image"])  # another run seed: another episode


def test_stream_noise_depends_on_the_seed_alone_and_survives_a_checkpoint():
    import cloudpickle

    from uarl.rl.crn import StreamNoise

    a, b, c = StreamNoise(3, np.full(2, 0.15)), StreamNoise(3, np.full(2, 0.15)), StreamNoise(4, np.full(2, 0.15))
    np.random.seed(0)
    first = [a() for _ in range(5)]
    np.random.seed(1)  # the global generator is not its stream
    b.reset()  # an episode's end does not restart it
    assert np.array_equal(np.stack(first), np.stack([b() for _ in range(5)]))
    assert not np.array_equal(np.stack(first), np.stack([c() for _ in range(5)]))
    restored = cloudpickle.loads(cloudpickle.dumps(a))  # saved with the model at a checkpoint
    assert np.array_equal(restored(), a()) and np.std(first) > 0.05


@pytest.mark.parametrize("stream", [True, False])
def test_correlated_noise_keeps_its_sd_lasts_its_correlation_and_runs_on_across_resets(stream):
    import cloudpickle

    from uarl.rl.crn import CorrelatedNoise, StreamNoise

    sigma = np.array([0.15, 0.3])
    white = StreamNoise(3, sigma)
    np.random.seed(0)
    noise = StreamNoise(3, sigma, rho=0.9) if stream else CorrelatedNoise(sigma, 0.9)
    x = np.stack([noise() for _ in range(20_000)])
    assert x.std(axis=0) == pytest.approx(sigma, rel=0.1)  # the stationary sd is action_noise's
    lag1 = [np.corrcoef(x[:-1, j], x[1:, j])[0, 1] for j in range(2)]
    assert lag1 == pytest.approx([0.9, 0.9], abs=0.03)
    w = np.stack([white() for _ in range(20_000)])
    assert abs(np.corrcoef(w[:-1, 0], w[1:, 0])[0, 1]) < 0.03  # rho 0: white, as every earlier run's
    copy = cloudpickle.loads(cloudpickle.dumps(noise))  # the process state travels with the checkpoint (and
    state = np.random.get_state()  # numpy's global generator with the resume's capture, uarl.rl.resume)
    again = copy()
    np.random.set_state(state)
    assert np.array_equal(again, noise())
    prev = noise.prev.copy()
    noise.reset()  # an episode's end, or a learn call at a checkpoint: the process goes on where it stood
    assert np.array_equal(noise.prev, prev)
    with pytest.raises(ValueError, match="noise_correlation"):
        CorrelatedNoise(sigma, 1.0)


def test_noise_correlation_is_an_option_of_the_noisy_algorithms_and_neutral_at_0():
    from uarl import behaviour

    base = config.validate({"algo": {"name": "ddpg"}})
    assert behaviour.identity(config.validate({"algo": {"noise_correlation": 0.0}}).algo) == behaviour.identity(base.algo)
    assert behaviour.identity(config.validate({"algo": {"noise_correlation": 0.9}}).algo) != behaviour.identity(base.algo)
    with pytest.raises(config.ConfigError, match="noise_correlation=0.9 is an option of ddpg and td3 only"):
        config.validate({"algo": {"name": "sac", "noise_correlation": 0.9}})
    with pytest.raises(config.ConfigError, match="noise_correlation"):
        config.validate({"algo": {"noise_correlation": 1.0}})


@pytest.mark.parametrize("estimator", ["mc_dropout", "mc_dropout_fast"])
def test_an_estimator_in_a_private_torch_stream_leaves_the_global_stream_alone(tmp_path, estimator):
    import torch

    from uarl.risk.estimators import RiskContext, build
    from uarl.rl import crn

    il, _ = _il_artifacts(tmp_path)
    est = crn.private(build(estimator, {"p": 0.3, "N": 4}, RiskContext(il_dir=il.dir, seed=0)), seed=5)
    images = np.random.default_rng(0).integers(0, 255, (2, 3, 64, 64), dtype=np.uint8)
    torch.manual_seed(11)
    before = torch.get_rng_state().clone()
    v1, v2 = est(images, [{}, {}]).signal, est(images, [{}, {}]).signal
    assert torch.equal(torch.get_rng_state(), before)  # the algorithm's stream: untouched
    assert not np.allclose(v1, v2)  # its own stream advances: new masks each call
    again = crn.private(build(estimator, {"p": 0.3, "N": 4}, RiskContext(il_dir=il.dir, seed=0)), seed=5)
    torch.manual_seed(99)  # whatever the global state, the private stream is the seed's
    np.testing.assert_allclose(again(images, [{}, {}]).signal, v1)


def test_paired_runs_with_common_random_numbers_share_their_episodes(tmp_path):
    from uarl.rl import crn

    conditions = [{"name": "baseline"},
                  {"name": "constant", "l_risk": 3.0, "risk": {"estimator": "constant", "params": {"g": 1.0}}}]
    study = _study(conditions=conditions, run={"common_random_numbers": True, "total_steps": 300})
    plain = _study(conditions=conditions)
    runs, off = rl.specs(study, _paths(tmp_path)), rl.specs(plain, _paths(tmp_path / "off"))
    assert runs[0].artifact.key != off[0].artifact.key  # a behaviour of its own
    assert "common_random_numbers" in runs[0].artifact.behaviour and "common_random_numbers" not in off[0].artifact.behaviour
    eps = []
    for r in runs:
        stopped = rl.run(r, threads=1, stop_after=150)  # and resumed from its checkpoint at 100
        assert stopped == r.artifact.staging
        ep, _ = _check_logs(rl.run(r, threads=1), study.run.total_steps)
        eps.append(ep)
        for i, g in ep.groupby("env"):  # env i's episodes are its seeds in order, none drawn twice
            ks = [next(k for k in range(200) if crn.episode_seed(3, i, k) == s) for s in g["episode_seed"]]
            assert ks == sorted(set(ks)) and ks[0] == 0
    a, b = eps
    assert not a[["end_step", "length"]].equals(b[["end_step", "length"]])  # the runs did differ
    for i in (0, 1):
        sa, sb = (e[e["env"] == i]["episode_seed"].to_numpy() for e in (a, b))
        n = min(len(sa), len(sb))
        assert n >= 2 and np.array_equal(sa[:n], sb[:n])  # the same episodes, whenever each started


def test_the_primary_pair_and_the_positive_control_are_trained_first(tmp_path):
    from uarl import records

    conditions = [{"name": "baseline"}, {"name": "half", "l_risk": 0.01, "risk": {"estimator": "constant", "params": {"g": 0.1}}},
                  {"name": "aware", "l_risk": 0.05, "risk": {"estimator": "constant", "params": {"g": 0.2}}, "role": "treatment"},
                  {"name": "constant", "l_risk": 0.05, "risk": {"estimator": "constant", "params": {"g": 0.1}}},
                  {"name": "oracle", "l_risk": 0.05, "risk": {"estimator": "oracle"}, "role": "positive_control"}]
    study = _study(conditions=conditions, run={"seeds": [0, 1]},
                   results={"primary_treatment": "aware", "primary_controls": ["constant"]})
    order = [(r.condition.name, r.seed) for r in records.plan(rl.specs(study, _paths(tmp_path)))]
    assert order == [("aware", 0), ("constant", 0), ("oracle", 0), ("aware", 1), ("constant", 1), ("oracle", 1),
                     ("baseline", 0), ("half", 0), ("baseline", 1), ("half", 1)]
    plain = _study(conditions=conditions[:2], run={"seeds": [0, 1]})  # no primary comparison: seed-major
    assert [(r.condition.name, r.seed) for r in records.plan(rl.specs(plain, _paths(tmp_path)))] == \
        [("baseline", 0), ("half", 0), ("baseline", 1), ("half", 1)]


def test_compiled_code_without_a_compiler_is_refused_before_any_run_starts(tmp_path, monkeypatch):
    """The defaults compile (``algo.encoder_compile``, ``mc_dropout_fast``'s ``compile``); on a CPU machine without a
    C++ compiler every run would fail a few seconds in: ``run_all`` refuses first, in one line naming the
    parameters and the way out, with nothing written."""
    from uarl.imitation import model

    il, cal = _il_artifacts(tmp_path)
    study = _study(algo={"encoder": "il_features", "encoder_compile": True},
                   conditions=[{"name": "baseline"}, {"name": "aware", "l_risk": 0.05,
                                                      "risk": {"estimator": "mc_dropout_fast", "params": {"N": 4, "compile": True}}}])
    runs = rl.specs(study, _paths(tmp_path), il, cal)
    assert [fanout.compiles(r) for r in runs] == [["algo.encoder_compile"], ["algo.encoder_compile", "conditions.aware.risk.params.compile"]]
    assert fanout.compiles(rl.specs(_study(algo={"encoder": "il_features"}), _paths(tmp_path), il, cal)[0]) == []
    monkeypatch.setattr(model, "cpp_compiler", lambda: None)
    with pytest.raises(RuntimeError, match=r"^algo.encoder_compile, conditions.aware.risk.params.compile = true: torch.compile "
                                           r"\(inductor\) needs a C\+\+ compiler .* allowed: install one, or run eager"):
        fanout.run_all(runs, progress=False)
    assert not (tmp_path / "rl").exists()


def test_bf16_asked_for_on_a_device_without_bf16_units_is_said_before_the_runs(tmp_path, monkeypatch):
    """Pinned bf16 (the second edition's 04 signal, a user's choice) runs anywhere, but emulated on a CPU without bf16
    units (6x slower on an AMD EPYC with AVX2 only): one warning naming the parameters before any run starts."""
    import warnings

    from uarl import precision

    il, cal = _il_artifacts(tmp_path)
    study = _study(algo={"encoder": "il_features", "encoder_dtype": "bfloat16"},
                   conditions=[{"name": "baseline"}, {"name": "aware", "l_risk": 0.05,
                                                      "risk": {"estimator": "mc_dropout_fast", "params": {"N": 4, "dtype": "float32"}}}])
    runs = rl.specs(study, _paths(tmp_path), il, cal)
    assert [fanout.bf16_params(r) for r in runs] == [["algo.encoder_dtype"], ["algo.encoder_dtype"]]
    monkeypatch.setattr(precision, "native_bf16", lambda prefer="auto": False)
    with pytest.warns(UserWarning, match=r"^algo.encoder_dtype = bfloat16 on a device without bf16 units .* 'auto' picks float32"):
        fanout.preflight(runs)
    monkeypatch.setattr(precision, "native_bf16", lambda prefer="auto": True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fanout.preflight(runs)
