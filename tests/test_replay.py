"""Identities by declared behaviour, kept honest by golden runs (issue 17).

* The committed golden runs replay (exactly, on their machine kind).
* A one-line change of what the reward or an estimator computes, made in a copy of the
  package's source and not declared, fails the replay, and the message names the component.
* Editing docstrings and comments of every module a run uses, or adding an option at its
  neutral value, keeps every committed record's key; a version bump re-keys them.
"""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from uarl import behaviour, config, golden, records
from uarl.artifacts import ArtifactError
from uarl.paths import ROOT, paths

RUN_MODULES = ("scenario/sim", "scenario/expert", "scenario/data", "imitation/model", "imitation/train",
               "imitation/uncertainty", "risk/estimators", "rl/reward", "rl/encoder", "rl/ddpg", "rl/train", "config",
               "pipeline", "behaviour", "artifacts", "records", "rl/algos", "rl/competence", "rl/logs")


def _copy(tmp_path: Path) -> Path:
    """A copy of the package and its goldens (the committed records linked, not copied)."""
    root = tmp_path / "src"
    shutil.copytree(ROOT / "uarl", root / "uarl", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(ROOT / "tests" / "golden", root / "tests" / "golden")
    shutil.copytree(ROOT / "params", root / "params")
    (root / "results" / "v1").mkdir(parents=True)
    os.symlink(ROOT / "results" / "v1" / "runs", root / "results" / "v1" / "runs")
    shutil.copy(ROOT / "results" / "v1" / "inputs.json", root / "results" / "v1" / "inputs.json")
    return root


def _edit(root: Path, module: str, old: str, new: str) -> None:
    f = root / "uarl" / f"{module}.py"
    text = f.read_text()
    assert text.count(old) == 1, f"the mutation's target line is not (once) in uarl/{module}.py: {old!r}"
    f.write_text(text.replace(old, new))


def _run(root: Path, code: str, kind: str = "") -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(root), "UARL_MACHINE_KIND": kind}
    return subprocess.run([sys.executable, "-c", code], cwd=root, env=env, capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def replayed():
    return golden.check()


def test_the_cross_kind_check_passes_an_unchanged_package(tmp_path):
    out = _run(ROOT, "import sys; from uarl import golden; sys.exit(golden.main(['check', 'uncertainty_aware']))",
               "OtherVendor-avx2")
    assert out.returncode == 0 and "against the" in out.stdout and "on OtherVendor-avx2" in out.stdout, out.stdout + out.stderr


def test_golden_runs_replay(replayed):
    lines = golden.verdict(replayed)
    assert not lines, "\n".join(lines)
    here = golden.machine_kind()
    if any(r["golden_kind"] == here for r in replayed):
        assert all(r["exact"] for r in replayed if not r.get("skipped"))  # on the goldens' own machine kind: bit for bit


def test_every_component_of_a_run_is_exercised_by_a_golden():
    kinds = {golden.golden_kind(case) for case in golden.CASES if case not in golden.NATIVE_ONLY}  # what this machine replays
    assert len(kinds) == 1, kinds  # every case from one kind's set
    kind = kinds.pop()
    used = set()
    for d in golden.GOLDEN.glob(f"{kind}/*/golden.json"):
        used |= set(json.loads(d.read_text())["behaviour"])
    assert {"scenario", "reward", "algo.ddpg", "algo.td3", "algo.sac", "training_loop", "encoder.il_features",
            "estimator.mc_dropout", "estimator.constant", "estimator.oracle", "observation.previous_action",
            "evaluation"} <= used
    demos = [json.loads(d.read_text())["behaviour"] for d in golden.GOLDEN.glob("*/demos/golden.json")]
    assert demos and all({"algo.demonstrations", "demonstrations.rl", "affordances.lane", "observation.history",
                          "encoder.privileged"} <= set(b) for b in demos)
    assert set(golden.CASES) == {d.parent.name for d in golden.GOLDEN.glob(f"{kind}/*/golden.json")}


def test_an_undeclared_change_of_the_observation_fails_the_replay_and_is_named(tmp_path):
    """The policy's input changes only after the warm-up, which a machine of another kind does not compare
    (``golden._close_warmup``): the two cases' goldens are written here first, under a kind of this machine's
    own, so that the replay compares bit for bit on whatever CPU the test runs."""
    root = _copy(tmp_path)
    kind = "Here-" + golden.machine_kind()
    w = _run(root, "from uarl import golden; golden.write(cases=['baseline', 'td3'])", kind)
    assert w.returncode == 0 and (root / "tests" / "golden" / kind / "td3" / "golden.json").exists(), w.stdout + w.stderr
    _edit(root, "rl/encoder", "self._prev = np.where(np.asarray(dones, dtype=bool)[:, None], 0.0, self._last)",
          "self._prev = np.where(np.asarray(dones, dtype=bool)[:, None], 0.0, 0.9 * self._last)")
    out = _run(root, "import sys; from uarl import golden; sys.exit(golden.main(['check', 'baseline', 'td3']))", kind)
    assert out.returncode == 1 and "golden run 'td3'" in out.stdout and "'observation.previous_action'" in out.stdout, \
        out.stdout + out.stderr
    assert "golden run 'baseline'" not in out.stdout


@pytest.mark.parametrize("kind", ["", "OtherVendor-avx2"])
def test_an_undeclared_change_of_an_estimator_fails_the_replay_and_is_named(tmp_path, kind):
    """Also on a machine kind without goldens of its own (the warm-up compared within a tolerance)."""
    root = _copy(tmp_path)
    _edit(root, "risk/estimators", "        var = self.variance(images)\n        return RiskOutput(g_of_variance(var), var)\n",
          "        var = self.variance(images)\n        return RiskOutput(g_of_variance(1.01 * var), var)\n")
    out = _run(root, "import sys; from uarl import golden; sys.exit(golden.main(['check', 'baseline', 'uncertainty_aware']))",
               kind)
    assert out.returncode == 1, out.stdout + out.stderr
    assert "golden run 'uncertainty_aware'" in out.stdout, out.stdout
    assert "undeclared behaviour change in ['estimator.mc_dropout', 'mc_dropout']" in out.stdout, out.stdout
    assert "golden run 'baseline'" not in out.stdout  # the baseline uses no estimator: it still replays


def test_an_undeclared_change_of_the_reward_fails_the_replay(tmp_path):
    root = _copy(tmp_path)
    _edit(root, "rl/reward", "reward = k.l_task * float(r_task) - k.l_coll * c_coll - k.l_risk * c_risk",
          "reward = 1.01 * k.l_task * float(r_task) - k.l_coll * c_coll - k.l_risk * c_risk")
    out = _run(root, "import sys; from uarl import golden; sys.exit(golden.main(['check', 'baseline']))")
    assert out.returncode == 1 and "undeclared behaviour change" in out.stdout and "'reward'" in out.stdout, out.stdout + out.stderr


def test_a_declared_change_asks_for_fresh_goldens(tmp_path):
    root = _copy(tmp_path)
    _edit(root, "rl/reward", "reward = k.l_task * float(r_task) - k.l_coll * c_coll - k.l_risk * c_risk",
          "reward = 1.01 * k.l_task * float(r_task) - k.l_coll * c_coll - k.l_risk * c_risk")
    v = behaviour.COMPONENTS["reward"][0]
    _edit(root, "behaviour", f'"reward": ({v}, ', f'"reward": ({v + 1}, ')
    out = _run(root, "import sys; from uarl import golden; sys.exit(golden.main(['check', 'baseline']))")
    assert out.returncode == 1 and "after declared change(s) of ['reward']" in out.stdout, out.stdout + out.stderr


KEYS = """
import json
from pathlib import Path
from uarl import config, records
from uarl.paths import paths
study = config.load("v1")
assert "new_option" in config.AlgoConfig.model_fields and study.algo.new_option == 3
specs = records.recorded_specs(study, paths("v1"))  # raises unless every record's key is computed again
keys = {s.artifact.dir.name for s in specs}
recorded = {p.name for p in Path("results/v1/runs").iterdir() if (p / "manifest.json").exists()}
assert keys == recorded, sorted(recorded - keys)[:3]
print("KEYS", len(keys))
"""


def test_docstrings_comments_and_neutral_options_keep_every_committed_key(tmp_path):
    root = _copy(tmp_path)
    for m in RUN_MODULES:
        f = root / "uarl" / f"{m}.py"
        text = f.read_text()
        assert text.startswith('"""'), m
        f.write_text('"""Edited docstring. ' + text[3:].replace("\nfrom __future__ import annotations\n",
                                                            "\nfrom __future__ import annotations\n# a new comment\n", 1))
    _edit(root, "config", "    share_features_extractor: bool = False\n",
          "    share_features_extractor: bool = False\n    new_option: PosInt = neutral(3)\n")
    out = _run(root, KEYS)
    assert out.returncode == 0 and "KEYS 80" in out.stdout, out.stdout + out.stderr


def test_a_version_bump_or_a_changed_option_rekeys_the_records(monkeypatch):
    study, P = config.load("v1"), paths("v1")
    assert len(records.recorded_specs(study, P)) == 80
    with pytest.raises(ArtifactError, match=r"no committed record .* \(80 of 80\)"):
        records.recorded_specs(config.load("v1", {"algo.gamma": 0.97}), P)
    v, what = behaviour.COMPONENTS["training_loop"]
    monkeypatch.setitem(behaviour.COMPONENTS, "training_loop", (v + 1, what))
    with pytest.raises(ArtifactError, match=r"\(80 of 80\)"):
        records.recorded_specs(study, P)
