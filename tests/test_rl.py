"""One RL run end to end at tiny scale: the maps it drives, its logs and steps, resume after a kill, its
encoders (IL features eager, compiled, bf16), its risk signal, its numerics, and the errors before it starts."""

import json
import os
import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from helpers import check_logs, check_steps, il_artifacts, run_paths, tiny_study

from uarl import pipeline
from uarl.rl import logs
from uarl.rl import competence, fanout
from uarl.rl import train as rl
from uarl.artifacts import Artifact, ArtifactError


def test_envs_drive_every_training_map_and_never_the_heldout_map(tmp_path):
    study = tiny_study(run={"n_envs": 4}, conditions=[{"name": "baseline"}])
    spec = rl.specs(study, run_paths(tmp_path))[0]
    assert spec.env_maps == ["track", "oval", "track", "oval"]
    assert study.env.heldout_map not in spec.env_maps


def test_killed_run_resumes_from_its_checkpoint_without_losing_or_duplicating_logs(tmp_path):
    study = tiny_study(conditions=[{"name": "baseline"}])
    spec = rl.specs(study, run_paths(tmp_path))[0]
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
    ep, _ = check_logs(out, man["steps"])
    pd.testing.assert_frame_equal(ep.iloc[: len(before)].reset_index(drop=True), before, check_dtype=False)
    assert len(ep) > len(before)
    steps = check_steps(out, ep)  # the step log neither lost nor duplicated a step across the restart
    assert steps["step"].is_monotonic_increasing or steps.groupby("env")["step"].apply(lambda s: s.is_monotonic_increasing).all()


def test_the_readers_mark_the_steps_the_aligned_schedule_scored(tmp_path):
    il, cal = il_artifacts(tmp_path)
    study = tiny_study(run={"total_steps": 160, "risk_schedule": "aligned"})
    _, aware = rl.specs(study, run_paths(tmp_path), il, cal)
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
    study = tiny_study(run={"total_steps": 160})
    il, cal = il_artifacts(tmp_path)
    base, aware = rl.specs(study, run_paths(tmp_path), il, cal)
    rl.run(aware, threads=1)
    ep, _ = check_logs(aware.artifact.dir, 160)
    assert ep["mean_g"].notna().all() and (ep["mean_g"] > 0).all() and (ep["c_risk"] > 0).any()
    steps = check_steps(aware.artifact.dir, ep)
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
    il2, cal2 = il_artifacts(tmp_path / "other", seed=1)
    base2, aware2 = rl.specs(study, run_paths(tmp_path), il2, cal2)
    assert aware2.artifact.key != aware.artifact.key and not aware2.artifact.is_valid()
    assert base2.artifact.key == base.artifact.key


def test_missing_il_artifact_fails_before_training(tmp_path):
    il = Artifact(root=tmp_path / "il", name="il", kind="imitation", params={})
    with pytest.raises(ArtifactError, match="no imitation artifact"):
        rl.specs(tiny_study(), run_paths(tmp_path), il, il)
    assert not (tmp_path / "rl").exists()


def test_il_features_runs_see_the_frozen_il_features_and_still_record_camera_frames(tmp_path):
    study = tiny_study(algo={"encoder": "il_features", "actor_warmup": 20}, run={"total_steps": 200, "diagnostics_every": 40})
    il, cal = il_artifacts(tmp_path)
    base, aware = rl.specs(study, run_paths(tmp_path), il, cal)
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
    il2, cal2 = il_artifacts(tmp_path / "other", seed=1)
    assert rl.specs(study, run_paths(tmp_path), il2, cal2)[0].artifact.key != base.artifact.key


def test_the_compiled_encoder_gives_the_eager_features_and_is_another_run(tmp_path):
    """``algo.encoder_compile`` (a make bench candidate): the same features up to float rounding, and, being
    other numerics, another identity; off, the identity is the one runs had before the option existed."""
    from uarl.rl.encoder import ILFeatures

    il, cal = il_artifacts(tmp_path)
    imgs = (np.random.default_rng(0).random((2, 3, 64, 64)) * 255).astype(np.uint8)
    eager, compiled = ILFeatures(il.dir, "cpu"), ILFeatures(il.dir, "cpu", compile=True)
    a, b = eager(imgs), compiled(imgs)
    assert a.shape == b.shape == (2, 64) and np.allclose(a, b, rtol=1e-4, atol=1e-5) and a.std() > 0
    assert np.allclose(compiled(imgs[:1]), a[:1], rtol=1e-4, atol=1e-5)  # another batch size: compiled again
    from uarl.paths import BUILD

    cache = os.environ["TORCHINDUCTOR_CACHE_DIR"]  # set by the compilation (inductor's default: the system's /tmp)
    assert cache == str(BUILD / "torchinductor")
    assert any(Path(cache).rglob("*")), "inductor wrote its kernels elsewhere than the build folder"
    import torch._inductor.codecache as codecache

    assert codecache._HEADER_DIR == os.path.join(cache, "precompiled_headers")  # its headers too
    study = tiny_study(algo={"encoder": "il_features"})
    on = tiny_study(algo={"encoder": "il_features", "encoder_compile": True})
    s0, s1 = rl.specs(study, run_paths(tmp_path), il, cal)[0], rl.specs(on, run_paths(tmp_path), il, cal)[0]
    assert s0.artifact.key != s1.artifact.key and "encoder_compile" not in json.dumps(s0.artifact.params)
    assert rl.make_encoder(s1).compiled and not rl.make_encoder(s0).compiled


def test_the_bf16_encoder_is_close_to_float32_and_is_another_run(tmp_path):
    """``algo.encoder_dtype: bfloat16`` (a make bench candidate): BatchNorm folded, bf16 convolutions; float32
    features within bf16's rounding of float32's, another identity; float32 leaves the identity as it was.
    Refused beside the CNN encoder (nothing to run in bf16 there)."""
    from uarl.rl.encoder import ILFeatures

    il, cal = il_artifacts(tmp_path)
    imgs = (np.random.default_rng(0).random((2, 3, 64, 64)) * 255).astype(np.uint8)
    a, b = ILFeatures(il.dir, "cpu")(imgs), ILFeatures(il.dir, "cpu", dtype="bfloat16")(imgs)
    assert b.dtype == np.float32 and b.shape == a.shape and not np.array_equal(a, b)
    assert np.linalg.norm(b - a) / np.linalg.norm(a) < 0.03
    study = tiny_study(algo={"encoder": "il_features"})
    s0 = rl.specs(study, run_paths(tmp_path), il, cal)[0]
    s1 = rl.specs(tiny_study(algo={"encoder": "il_features", "encoder_dtype": "bfloat16"}), run_paths(tmp_path), il, cal)[0]
    s2 = rl.specs(tiny_study(algo={"encoder": "il_features", "encoder_dtype": "float32"}), run_paths(tmp_path), il, cal)[0]
    assert s0.artifact.key != s1.artifact.key and s2.artifact.key == s0.artifact.key
    assert "encoder_dtype" not in json.dumps(s0.artifact.params) and str(rl.make_encoder(s1).dtype) == "torch.bfloat16"
    with pytest.raises(Exception, match="encoder_dtype='bfloat16' is an option of encoder 'il_features' only"):
        tiny_study(algo={"encoder": "cnn", "encoder_dtype": "bfloat16"})
    with pytest.raises(Exception, match="encoder_dtype"):
        tiny_study(algo={"encoder": "il_features", "encoder_dtype": "float16"})


def test_the_default_numerics_train_evaluate_and_log_their_risk_end_to_end(tmp_path):
    """The defaults' agent since issue 18 (bf16 encoder, aligned schedule, mc_dropout_fast; compile is tested
    above and in test_bench) through a whole run: training, the risk term on the scored steps, the final policy's
    evaluation."""
    study = tiny_study(run={"total_steps": 160, "risk_schedule": "aligned", "common_random_numbers": True,
                        "eval_episodes_per_map": 1},
                   algo={"encoder": "il_features", "encoder_dtype": "bfloat16"},
                   conditions=[{"name": "baseline"},
                               {"name": "aware", "l_risk": 0.05, "risk": {"estimator": "mc_dropout_fast", "params": {"N": 4}}}])
    il, cal = il_artifacts(tmp_path)
    _, aware = rl.specs(study, run_paths(tmp_path), il, cal)
    rl.run(aware, threads=1)
    ep, _ = check_logs(aware.artifact.dir, 160)
    steps = check_steps(aware.artifact.dir, ep)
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
        rl.specs(tiny_study(algo={"encoder": "il_features"}, conditions=[{"name": "baseline"}]), run_paths(tmp_path))


def test_random_policy_reference():
    df = competence.random_policy_distance(["oval"], 3, seed=0, duration=10.0)
    assert len(df) == 3 and (df["distance"] >= 0).all()


def test_compare_table_of_finished_runs_at_equal_transitions(tmp_path):
    from uarl.analysis import compare

    a = tiny_study(conditions=[{"name": "baseline"}], run={"total_steps": 120, "seeds": [0, 1], "duration": 2.0})
    b = tiny_study(conditions=[{"name": "baseline"}], run={"total_steps": 100, "seeds": [0], "duration": 2.0})
    runs_a, [run_b] = rl.specs(a, run_paths(tmp_path)), rl.specs(b, run_paths(tmp_path / "b"))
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


def test_compiled_code_without_a_compiler_is_refused_before_any_run_starts(tmp_path, monkeypatch):
    """The defaults compile (``algo.encoder_compile``, ``mc_dropout_fast``'s ``compile``); on a CPU machine without a
    C++ compiler every run would fail a few seconds in: ``run_all`` refuses first, in one line naming the
    parameters and the way out, with nothing written."""
    from uarl.imitation import model

    il, cal = il_artifacts(tmp_path)
    study = tiny_study(algo={"encoder": "il_features", "encoder_compile": True},
                   conditions=[{"name": "baseline"}, {"name": "aware", "l_risk": 0.05,
                                                      "risk": {"estimator": "mc_dropout_fast", "params": {"N": 4, "compile": True}}}])
    runs = rl.specs(study, run_paths(tmp_path), il, cal)
    assert [fanout.compiles(r) for r in runs] == [["algo.encoder_compile"], ["algo.encoder_compile", "conditions.aware.risk.params.compile"]]
    assert fanout.compiles(rl.specs(tiny_study(algo={"encoder": "il_features"}), run_paths(tmp_path), il, cal)[0]) == []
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

    il, cal = il_artifacts(tmp_path)
    study = tiny_study(algo={"encoder": "il_features", "encoder_dtype": "bfloat16"},
                   conditions=[{"name": "baseline"}, {"name": "aware", "l_risk": 0.05,
                                                      "risk": {"estimator": "mc_dropout_fast", "params": {"N": 4, "dtype": "float32"}}}])
    runs = rl.specs(study, run_paths(tmp_path), il, cal)
    assert [fanout.bf16_params(r) for r in runs] == [["algo.encoder_dtype"], ["algo.encoder_dtype"]]
    monkeypatch.setattr(precision, "native_bf16", lambda prefer="auto": False)
    with pytest.warns(UserWarning, match=r"^algo.encoder_dtype = bfloat16 on a device without bf16 units .* 'auto' picks float32"):
        fanout.preflight(runs)
    monkeypatch.setattr(precision, "native_bf16", lambda prefer="auto": True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fanout.preflight(runs)

