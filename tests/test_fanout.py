"""Running many runs: the local pool and Ray (one machine, a killed task, a killed driver, a multi-node
cluster losing a node), one writer per run, recording every finished run."""

import json
import os
import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pandas as pd
import pytest
from helpers import check_logs, check_steps, il_artifacts, run_paths, tiny_study

from uarl import config
from uarl.rl import logs
from uarl.rl import fanout
from uarl.rl import train as rl
from uarl.artifacts import ArtifactError


def test_a_second_writer_of_the_same_run_fails_clearly(tmp_path):
    [spec] = rl.specs(tiny_study(conditions=[{"name": "baseline"}]), run_paths(tmp_path))
    with spec.artifact.lock():
        with pytest.raises(ArtifactError, match=r"being written by another process \(pid \d+\)"):
            rl.run(spec, threads=1)


def test_killing_the_parent_leaves_no_worker_behind(tmp_path):
    study = tiny_study(conditions=[{"name": "baseline"}], run={"total_steps": 20_000})
    [spec] = rl.specs(study, run_paths(tmp_path))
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


def test_ray_backend_gives_the_same_logs_as_the_local_pool(tmp_path):
    study = tiny_study(run={"total_steps": 120})
    il, cal = il_artifacts(tmp_path)
    local = rl.specs(study, run_paths(tmp_path / "local"), il, cal)
    remote = rl.specs(study, run_paths(tmp_path / "ray"), il, cal)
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

    study = tiny_study(conditions=[{"name": "baseline"}], run={"total_steps": 400, "checkpoint_every": 100})
    [spec] = rl.specs(study, run_paths(tmp_path))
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
    check_logs(out, man["steps"])
    # its node health check relaxed: a busy machine must not declare its own raylet dead
    assert {k: config.get(k) for k in fanout.LOCAL_RAY_SYSTEM_CONFIG} == fanout.LOCAL_RAY_SYSTEM_CONFIG


def test_train_and_record_records_every_finished_run_and_skips_recorded_ones(tmp_path):
    from uarl import records

    P = SimpleNamespace(profile="test", rl=tmp_path / "rl", records=tmp_path / "results" / "runs", require_clean=False)
    runs = rl.specs(tiny_study(conditions=[{"name": "baseline"}], run={"total_steps": 80, "seeds": [3, 4]}), P)
    fanout.train_and_record(runs, runs, poll_s=0.2, workers=2, progress=False)
    assert all(records.is_recorded(r) for r in runs)
    import shutil

    shutil.rmtree(runs[0].artifact.dir)
    assert records.plan(runs) == []  # recorded: nothing to train
    assert records.plan(runs, need_models=runs[:1]) == runs[:1]  # unless a later notebook drives its model
    # a run with no record goes before one retrained only for its model, whatever their seeds
    later = rl.specs(tiny_study(conditions=[{"name": "baseline"}], run={"total_steps": 80, "seeds": [5]}), P)
    assert records.plan(runs + later, need_models=runs[:1]) == later + runs[:1]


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
    study = tiny_study(conditions=[{"name": "baseline"}], run={"total_steps": 20_000})
    [spec] = rl.specs(study, run_paths(tmp_path))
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


def test_runs_on_a_multi_node_ray_cluster_survive_the_loss_of_a_node(tmp_path):
    """A real two-node Ray cluster on this machine (ray.cluster_utils.Cluster): the runs land on both
    nodes; the node of one is removed after its first checkpoint; its task is retried on the other
    node and resumes from the checkpoint, its logs neither lost nor duplicated."""
    import threading

    import psutil
    import ray
    from ray.cluster_utils import Cluster

    study = tiny_study(conditions=[{"name": "baseline"}], run={"total_steps": 600, "checkpoint_every": 100, "seeds": [3, 4]})
    runs = rl.specs(study, run_paths(tmp_path))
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
        check_logs(d, r.artifact.manifest()["steps"])
        check_steps(d, pd.read_csv(d / rl.EPISODES))
    assert fanout.RAY_NODES[victim.artifact.dir.name] != second.unique_id  # finished on the node that remained


def test_the_primary_pair_and_the_positive_control_are_trained_first(tmp_path):
    from uarl import records

    conditions = [{"name": "baseline"}, {"name": "half", "l_risk": 0.01, "risk": {"estimator": "constant", "params": {"g": 0.1}}},
                  {"name": "aware", "l_risk": 0.05, "risk": {"estimator": "constant", "params": {"g": 0.2}}, "role": "treatment"},
                  {"name": "constant", "l_risk": 0.05, "risk": {"estimator": "constant", "params": {"g": 0.1}}},
                  {"name": "oracle", "l_risk": 0.05, "risk": {"estimator": "oracle"}, "role": "positive_control"}]
    study = tiny_study(conditions=conditions, run={"seeds": [0, 1]},
                   results={"primary_treatment": "aware", "primary_controls": ["constant"]})
    order = [(r.condition.name, r.seed) for r in records.plan(rl.specs(study, run_paths(tmp_path)))]
    assert order == [("aware", 0), ("constant", 0), ("oracle", 0), ("aware", 1), ("constant", 1), ("oracle", 1),
                     ("baseline", 0), ("half", 0), ("baseline", 1), ("half", 1)]
    plain = tiny_study(conditions=conditions[:2], run={"seeds": [0, 1]})  # no primary comparison: seed-major
    assert [(r.condition.name, r.seed) for r in records.plan(rl.specs(plain, run_paths(tmp_path)))] == \
        [("baseline", 0), ("half", 0), ("baseline", 1), ("half", 1)]

