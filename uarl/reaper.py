"""Nothing outlives a killed notebook: a watchdog that ends a process's descendants when it dies.

Pool workers die with their parent through ``PR_SET_PDEATHSIG`` (``uarl.scenario.data.die_with_parent``),
but a local Ray instance starts daemons (GCS server, raylet, dashboard and runtime-env agents)
that ``kill -9`` of the driver leaves running. ``Reaper`` starts a small process that the
kernel signals when the driver dies (``PR_SET_PDEATHSIG``); until then it keeps a snapshot of
the driver's descendants (psutil, every ``poll_s``), and when the driver is gone it kills
every process of the last snapshot that is still the same process, and every process whose
command line names one of the markers the driver registered (Ray's session folder).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

WATCH = r"""
import ctypes, os, signal, sys, time
import psutil

parent, markers_file, poll = int(sys.argv[1]), sys.argv[2], float(sys.argv[3])
gone = []
signal.signal(signal.SIGTERM, lambda *_: gone.append(1))
ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG: told when the driver dies
try:
    me = psutil.Process(parent)
except psutil.NoSuchProcess:
    sys.exit(0)
snapshot = {}
while not gone and me.is_running():
    try:
        snapshot = {p.pid: p.create_time() for p in me.children(recursive=True) if p.pid != os.getpid()}
    except psutil.Error:
        pass
    time.sleep(poll)
if os.path.exists(markers_file + ".done"):  # the driver finished cleanly: nothing to reap
    sys.exit(0)
markers = [m for m in open(markers_file).read().splitlines() if m] if os.path.exists(markers_file) else []
victims = []
for pid, created in snapshot.items():
    try:
        p = psutil.Process(pid)
        if abs(p.create_time() - created) < 1e-3:
            victims.append(p)
    except psutil.Error:
        pass
if markers:
    for p in psutil.process_iter(["cmdline"]):
        try:
            if p.pid != os.getpid() and any(m in " ".join(p.info["cmdline"] or []) for m in markers):
                victims.append(p)
        except psutil.Error:
            pass
for p in victims:
    try:
        p.kill()
    except psutil.Error:
        pass
os.unlink(markers_file) if os.path.exists(markers_file) else None
"""


class Reaper:
    """``with Reaper() as r: ...; r.mark(text)``: if this process dies inside the block (even by
    SIGKILL), its descendants and every process whose command line contains a marked text are
    killed; leaving the block normally stops the watchdog and kills nothing."""

    def __init__(self, poll_s: float = 0.5) -> None:
        self.poll_s = poll_s

    def __enter__(self) -> "Reaper":
        fd, self.markers = tempfile.mkstemp(prefix="uarl-reaper-", suffix=".txt")
        os.close(fd)
        self.proc = subprocess.Popen([sys.executable, "-c", WATCH, str(os.getpid()), self.markers, str(self.poll_s)],
                                     stdin=subprocess.DEVNULL, start_new_session=True)
        return self

    def mark(self, text: str) -> None:
        with open(self.markers, "a") as f:
            f.write(str(text) + "\n")

    def __exit__(self, *exc) -> None:
        Path(self.markers + ".done").touch()
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        for f in (self.markers, self.markers + ".done"):
            Path(f).unlink(missing_ok=True)
