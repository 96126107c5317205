"""The study and tuning runners (scripts/*_in_worktree.sh): one runner per profile or round, and a record that
does not verify (a copy killed half-way, a corrupt folder) is never put under a record's name, nor committed."""

import fcntl
import json
import os
import subprocess

from uarl.paths import ROOT


def _script(*args, env=None):
    return subprocess.run(["bash", str(ROOT / "scripts" / "study_in_worktree.sh"), *args], capture_output=True, text=True,
                          timeout=120, env={**os.environ, **(env or {})})


def test_a_second_runner_of_a_profile_is_refused_naming_the_first():
    with open("/tmp/uarl-paper_sac.runner.lock", "w") as held:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with open("/tmp/uarl-paper_sac.runner.lock.pid", "w") as f:
            f.write("4242")
        r = _script("sync", "paper_sac", "/nonexistent", env={"ONCE": "1"})
    assert r.returncode == 2 and "already has a runner (pid 4242)" in r.stderr, r.stderr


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
