"""Many runs at once: a local process pool or one Ray task per run, progress bars, and the watcher that records
each run the moment it finishes (``train_and_record``). Every backend runs the same ``uarl.rl.train.run(spec)``:
same identities, same logs; ``preflight`` refuses, before any run starts, what would fail every one of them.
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing as mp
import os
import threading
import time
import warnings
from pathlib import Path

from tqdm import tqdm

from uarl import artifacts, encoders, records
from uarl.pipeline import RunSpec
from uarl.plumbing import device, die_with_parent
from uarl.reaper import Reaper
from uarl.rl.logs import PROGRESS
from uarl.rl.train import run


def _run_job(args: tuple) -> str:
    spec, threads = args
    return str(run(spec, threads=threads))


def _poll_bars(bars, runs, total: int) -> None:
    for bar, r in zip(bars, runs):
        for p in (r.artifact.staging / PROGRESS, r.artifact.dir / PROGRESS):
            try:
                info = artifacts.read_json(p)
            except (FileNotFoundError, json.JSONDecodeError):
                continue
            bar.n = min(info["steps"], total)
            bar.set_postfix(episodes=info["episodes"], collisions=info["collisions"], refresh=False)
            bar.refresh()


def compiles(spec: RunSpec) -> list[str]:
    """The parameters of a run that ask for compiled code (``algo.encoder_compile``, an estimator's ``compile``)."""
    out = ["algo.encoder_compile"] if "encoder_compile" in encoders.get(spec.study.algo.encoder).options and spec.study.algo.encoder_compile else []
    if spec.condition.risk is not None and spec.condition.risk.params.get("compile"):
        out.append(f"conditions.{spec.condition.name}.risk.params.compile")
    return out


def bf16_params(spec: RunSpec) -> list[str]:
    """The parameters of a run that ask for bf16 convolutions (``algo.encoder_dtype``, an estimator's ``dtype``)."""
    out = ["algo.encoder_dtype"] if "encoder_dtype" in encoders.get(spec.study.algo.encoder).options and spec.study.algo.encoder_dtype == "bfloat16" else []
    if spec.condition.risk is not None and spec.condition.risk.params.get("dtype") == "bfloat16":
        out.append(f"conditions.{spec.condition.name}.risk.params.dtype")
    return out


def preflight(runs: list[RunSpec]) -> None:
    """What would fail every run a few seconds in, refused before any starts (one line naming the parameter);
    what would only make them slow (bf16 asked for on a device without bf16 units), said in one warning."""
    import torch

    from uarl.imitation.model import require_compiler
    from uarl.precision import native_bf16

    asked = sorted({p for r in runs for p in compiles(r)})
    if asked and not (torch.cuda.is_available() and runs[0].study.run.device != "cpu"):
        require_compiler(", ".join(asked) + " = true")
    slow = sorted({p for r in runs for p in bf16_params(r)})
    if slow and not native_bf16(runs[0].study.run.device):
        warnings.warn(f"{', '.join(slow)} = bfloat16 on a device without bf16 units ({artifacts.machine()['cpu'] or 'this CPU'}): "
                      "emulated, ~6x slower than float32 (measured on an AMD EPYC with AVX2 only); 'auto' picks float32 "
                      "here (another precision: other runs, other keys)", stacklevel=2)


def run_all(runs: list[RunSpec], workers: int = 0, progress: bool = True, backend: str = "local",
            address: str | None = None, max_retries: int = 3) -> list[Path]:
    """Every run as an independent task, with a progress bar each; returns the run folders.

    ``backend="local"``: a process pool on this machine (up to ``workers``, 0 = one per
    core); workers die with the notebook process (PR_SET_PDEATHSIG). ``backend="ray"``: one
    Ray task per run with one CPU (one GPU where the run's device is CUDA): a local Ray
    instance, or the cluster at ``address`` (``ray start --head`` / ``ray start --address``;
    the build folder must be the same shared path on every node). A task whose worker dies
    is retried (``max_retries``) and resumes from its run's last checkpoint. Both backends
    run the same ``run(spec)``: same identities, same logs.
    """
    names = [r.artifact.dir.name for r in runs]
    if len(set(names)) != len(names):
        raise ValueError(f"runs must be distinct: {names}")
    if backend not in ("local", "ray"):
        raise ValueError(f"backend={backend!r}: allowed 'local' or 'ray'")
    if not runs:
        return []
    preflight(runs)
    total = runs[0].study.run.total_steps
    bars = [tqdm(total=total, desc=r.name, position=i, unit="step", disable=not progress, leave=True) for i, r in enumerate(runs)]
    try:
        if backend == "ray":
            out = _run_all_ray(runs, bars, total, address, max_retries)
        else:
            out = _run_all_local(runs, bars, total, workers)
    finally:
        for b in bars:
            b.close()
    return out


def _run_all_local(runs, bars, total: int, workers: int) -> list[Path]:
    cores = os.cpu_count() or 1
    workers = min(workers or cores, len(runs))
    threads = max(1, cores // workers)
    ctx = mp.get_context("spawn")  # torch in the workers: no fork after torch has started threads
    with ctx.Pool(workers, initializer=die_with_parent) as pool:
        pending = [pool.apply_async(_run_job, ((r, threads),)) for r in runs]
        while True:
            _poll_bars(bars, runs, total)
            if all(p.ready() for p in pending):
                break
            time.sleep(1.0)
        out = [Path(p.get()) for p in pending]  # re-raises a worker's exception
    _poll_bars(bars, runs, total)
    return out


LOCAL_RAY_SYSTEM_CONFIG = {"health_check_failure_threshold": 60, "health_check_period_ms": 5000,
                           "health_check_timeout_ms": 30000}
"""A local Ray instance's node health check, relaxed: with every core busy training, the default
detector (5 missed checks of 3 s) once marked this machine's own raylet dead mid-run
(``LocalRayletDiedError`` in a full test run beside training). A local node cannot be lost to the
network; a worker's death is still seen at once (its socket), so retries are not slowed."""

RAY_NODES: dict[str, str] = {}
"""Run folder name -> the Ray node that finished it (the last ``run_all`` with the Ray backend)."""


def _ray_job(spec: RunSpec) -> tuple[str, str]:
    import ray

    die_with_parent()
    return str(run(spec, threads=1)), ray.get_runtime_context().get_node_id()


def _run_all_ray(runs, bars, total: int, address: str | None, max_retries: int) -> list[Path]:
    import ray

    started = not ray.is_initialized()
    # a local Ray instance's daemons would outlive a kill -9 of this process: a watchdog reaps them
    with (Reaper() if started and address is None else contextlib.nullcontext()) as reaper:
        if started:
            # the package travels to the workers through the working directory only on a cluster;
            # locally the workers import it from this environment like the notebook does
            local = {"_system_config": LOCAL_RAY_SYSTEM_CONFIG} if address is None else {}
            # address None: a local instance of its own ("local"), never one that happens to run on this machine
            # (Ray's default would join any Ray found here: another study's, another test's cluster)
            ray.init(address=address or "local", include_dashboard=False, log_to_driver=False, configure_logging=False,
                     runtime_env={"env_vars": {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}}, **local)
            if reaper is not None:
                reaper.mark(ray._private.worker._global_node.get_session_dir_path())
        return _ray_tasks(ray, runs, bars, total, max_retries, started)


def _ray_tasks(ray, runs, bars, total: int, max_retries: int, started: bool) -> list[Path]:
    try:
        gpus = 1 if device(runs[0].study.run.device).type == "cuda" else 0
        task = ray.remote(num_cpus=1, num_gpus=gpus, max_retries=max_retries)(_ray_job)
        pending = {task.remote(r): i for i, r in enumerate(runs)}
        out: list[Path | None] = [None] * len(runs)
        while pending:
            done, _ = ray.wait(list(pending), num_returns=len(pending), timeout=1.0)
            for ref in done:
                i = pending.pop(ref)
                path, node = ray.get(ref)  # re-raises a task's exception
                out[i] = Path(path)
                RAY_NODES[runs[i].artifact.dir.name] = node
            _poll_bars(bars, runs, total)
    finally:
        if started:
            ray.shutdown()
    for r, p in zip(runs, out):
        if not r.artifact.is_valid():
            raise artifacts.ArtifactError(f"{r.name}: the Ray task finished but {r.artifact.dir} is not a valid run here: "
                                          "on a cluster the build folder must be one shared path on every node")
    return [p for p in out if p is not None]


def train_and_record(todo, runs, *, poll_s: float = 20.0, **run_all_kwargs) -> None:
    """Train ``todo`` (``run_all``) and export every run of ``runs`` to its record as soon as
    it is complete (a watcher thread, every ``poll_s`` seconds, and once at the end), so that a
    study cut short (a session that ends, a machine taken back) keeps every run that finished."""
    done: set[str] = set()  # exported in this call: not hashed again at every poll

    def export_finished() -> None:
        for r in runs:
            name = r.artifact.dir.name
            if name not in done and r.record_root is not None and r.artifact.is_valid():
                records.export(r)
                done.add(name)

    stop = threading.Event()

    def watch() -> None:
        while not stop.wait(poll_s):
            try:
                export_finished()
            except Exception:  # noqa: BLE001 - a failed copy is retried at the next poll and at the end
                pass

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    try:
        if todo:
            run_all(todo, **run_all_kwargs)
    finally:
        stop.set()
        watcher.join()
        export_finished()
