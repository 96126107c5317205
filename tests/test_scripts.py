"""The study and tuning runners (scripts/*_in_worktree.sh): one runner per profile or round, and a record that
does not verify (a copy killed half-way, a corrupt folder) is never put under a record's name, nor committed."""

import fcntl
import json
import os
import subprocess

from uarl.paths import ROOT


import pytest


@pytest.fixture(autouse=True)
def runner_tmp(tmp_path, monkeypatch):
    """The tests' own lock, logs and worktrees: never the real runner's of this checkout."""
    d = tmp_path / "runner"
    monkeypatch.setenv("UARL_RUNNER_TMP", str(d))
    return d


def _script(*args, env=None):
    return subprocess.run(["bash", str(ROOT / "scripts" / "study_in_worktree.sh"), *args], capture_output=True, text=True,
                          timeout=120, env={**os.environ, **(env or {})})


def test_a_second_runner_of_a_profile_is_refused_naming_the_first(runner_tmp):
    runner_tmp.mkdir()
    with open(runner_tmp / "paper_sac.runner.lock", "w") as held:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with open(runner_tmp / "paper_sac.runner.lock.pid", "w") as f:
            f.write("4242")
        r = _script("sync", "paper_sac", "/nonexistent", env={"ONCE": "1"})
    assert r.returncode == 2 and "already has a runner (pid 4242)" in r.stderr, r.stderr


def test_the_runners_lock_is_this_checkouts_and_no_child_inherits_it(runner_tmp):
    """Another checkout's runner (another UARL_RUNNER_TMP) does not block this one; the training never holds the lock."""
    other = runner_tmp.parent / "other"
    other.mkdir()
    with open(other / "paper_sac.runner.lock", "w") as held:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        r = _script("sync", "paper_sac", "/nonexistent", env={"ONCE": "1"})
    assert r.returncode == 0, r.stderr
    for name in ("study_in_worktree.sh", "tuning_in_worktree.sh"):
        text = (ROOT / "scripts" / name).read_text()
        assert "/tmp/uarl-$profile" not in text and "/tmp/uarl-tune-$round" not in text
        assert text.count("exec 9>&-") == (2 if name.startswith("study") else 1)  # children never inherit the lock


def test_a_record_that_does_not_verify_is_never_copied_under_its_name(tmp_path):
    run = "baseline_seed0-000000000000"
    src = tmp_path / "results" / "paper_sac" / "runs" / run
    src.mkdir(parents=True)
    (src / "episodes.csv").write_text("a\n1\n")  # a half copy: the manifest lists a file that is not there
    (src / "manifest.json").write_text(json.dumps({"key": "000000000000", "files": {"episodes.csv": "0" * 64,
                                                                                     "steps.parquet": "0" * 64}}))
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout
    r = _script("sync", "paper_sac", str(tmp_path), env={"ONCE": "1"})
    assert r.returncode == 0, r.stderr
    assert "does not verify: not committed" in r.stderr
    assert not (ROOT / "results" / "paper_sac" / "runs" / run).exists()
    assert not list((ROOT / "results" / "paper_sac" / "runs").glob(".*.partial"))
    assert subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout == head


def test_machine_kinds_name_the_vector_units():
    from uarl.artifacts import machine_kind

    assert machine_kind("Intel(R) Xeon(R) Platinum", {"avx2", "avx512f", "amx_bf16"}) == "intel-amx"
    assert machine_kind("AMD EPYC 9B14", {"avx2", "avx512f", "avx512_bf16"}) == "amd-avx512bf16"
    assert machine_kind("AMD EPYC 7B13", {"avx2"}) == "amd-avx2"


def test_a_seed_with_arms_on_another_machine_kind_is_left_to_that_kind(tmp_path):
    """run.one_kind_per_seed: a runner never trains an arm of a seed whose recorded arms ran on another kind."""
    from types import SimpleNamespace

    from uarl import config, records
    from uarl.rl import train as rl

    study = config.validate({"run": {"seeds": [0, 1], "one_kind_per_seed": True, "total_steps": 100},
                             "algo": {"encoder": "privileged"},
                             "conditions": [{"name": "baseline"}, {"name": "k", "l_risk": 0.01,
                                                                   "risk": {"estimator": "constant", "params": {"g": 0.1}}}]})
    P = SimpleNamespace(profile="test", rl=tmp_path / "rl", records=tmp_path / "runs", require_clean=False)
    runs = rl.specs(study, P)
    base0 = next(r for r in runs if r.seed == 0 and r.condition.name == "baseline")
    rec = tmp_path / "runs" / base0.artifact.dir.name
    rec.mkdir(parents=True)
    (rec / "manifest.json").write_text(json.dumps({"key": base0.artifact.key, "machine": {"cpu": "X", "kind": "intel-amx"}}))
    said = []
    todo = [r for r in runs if r is not base0]
    kept = records.for_this_kind(todo, runs, here="amd-avx2", say=said.append)
    assert {(r.condition.name, r.seed) for r in kept} == {("baseline", 1), ("k", 1)}
    assert len(said) == 1 and "seed 0" in said[0] and "intel-amx" in said[0]
    assert len(records.for_this_kind(todo, runs, here="intel-amx", say=said.append)) == 3
