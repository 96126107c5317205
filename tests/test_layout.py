"""The package's architecture: no import cycles (module level or inside functions), and the analysis
imports neither the simulator nor pygame."""

import ast
import subprocess
import sys
import typing

import pytest

from uarl.paths import ROOT


def _imports(path) -> set[str]:
    """``uarl`` modules a module imports anywhere (functions included), except under ``if TYPE_CHECKING``."""
    tree = ast.parse(path.read_text())
    skip = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If) and getattr(node.test, "id", "") == "TYPE_CHECKING"
            for n in ast.walk(node)}
    out = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.ImportFrom) and node.module and (node.module == "uarl" or node.module.startswith("uarl.")):
            base = node.module[len("uarl"):].lstrip(".")
            out.add(base)  # the module (or package) itself
            out |= {f"{base}.{a.name}".lstrip(".") for a in node.names}  # a submodule imported by name
        elif isinstance(node, ast.Import):
            out |= {a.name[len("uarl."):] for a in node.names if a.name.startswith("uarl.")}
    return out


def modules() -> dict[str, object]:
    """Dotted name (within ``uarl``) -> file, packages by their ``__init__``."""
    out = {}
    for p in (ROOT / "uarl").rglob("*.py"):
        rel = p.relative_to(ROOT / "uarl").with_suffix("")
        parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
        if parts:
            out[".".join(parts)] = p
    return out


def graph() -> dict[str, set[str]]:
    mods = modules()
    return {m: (_imports(p) & set(mods)) - {m} for m, p in mods.items()}


def test_the_study_parts_are_subpackages():
    mods = modules()
    for part in ("scenario", "imitation", "risk", "rl", "analysis"):
        assert part in mods and mods[part].name == "__init__.py" and mods[part].read_text().startswith('"""'), part
    assert {"scenario.sim", "imitation.model", "risk.estimators", "rl.train", "rl.logs", "analysis.protocol"} <= set(mods)


def cycles(g: dict[str, set[str]]) -> list[list[str]]:
    found, state = [], {}

    def visit(n, path):
        state[n] = "open"
        for d in sorted(g.get(n, ())):
            if state.get(d) == "open":
                found.append(path[path.index(d):] + [d])
            elif d not in state:
                visit(d, path + [d])
        state[n] = "done"

    for n in sorted(g):
        if n not in state:
            visit(n, [n])
    return found


def test_the_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c", "a"]]


def test_no_import_cycles():
    assert cycles(graph()) == []


def test_the_analysis_imports_neither_the_simulator_nor_pygame():
    code = ("import sys; import uarl, uarl.analysis.protocol, uarl.analysis.ledger, uarl.rl.logs, uarl.records, uarl.config, uarl.stages; "
            "print(sorted(m for m in ('pygame', 'highway_env', 'uarl.scenario.sim', 'torch', 'stable_baselines3') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


def test_the_env_is_registered_by_importing_uarl_and_loads_the_simulator_on_make():
    code = ("import sys, gymnasium as gym, uarl; assert 'highway_env' not in sys.modules; "
            "env = gym.make('uarl/Town-v0', disable_env_checker=True); print(env.reset(seed=0)[0]['image'].shape)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "(3, 64, 64)"


def test_an_estimator_declares_the_components_its_runs_depend_on():
    """Every estimator that runs the IL network (or its architecture) declares il_network, and the MC ones
    mc_dropout, in the registry; a run's behaviour components come from there (no name is matched outside)."""
    from uarl import behaviour
    from uarl.risk.estimators import REGISTRY

    for name, cls in REGISTRY.items():
        if cls.runs_network or "imitation" in cls.needs:
            assert "il_network" in cls.components, f"estimator {name!r} reads the IL network but does not declare it"
        assert set(cls.components) <= set(behaviour.COMPONENTS), name
        got = behaviour.rl_run(name, "il_features", estimator_components=cls.components)
        assert behaviour.estimator(name) in got and set(cls.components) <= set(got)
    # the keys of the committed runs stay: the declarations give what the names used to
    assert REGISTRY["mc_dropout_last"].components == ("il_network", "mc_dropout")
    assert REGISTRY["constant"].components == () and REGISTRY["oracle"].components == ()


LONG_MODULES = {
    "config": "the schema of every section, its loader, the override parser and the migration of old records",
    "analysis.ledger": "every claim of the ledger, each a short function, and how verdicts are marked",
    "analysis.dose": "the dose-response: its interpolation (the frontier), its fitted model and the checks of it",
    "scenario.sim": "the environment, its vehicles and its camera: highway-env's layout of one env per module",
    "bench": "make bench's sections (simulator, data, MC dropout, RL, the next edition's arms), each timing its "
             "candidates side by side in one process",
    "risk.estimators": "the estimator registry and every estimator (each a short class)",
    "records": "committed run records, their verification, upstream artifacts and the competence reference",
    "artifacts": "atomic files, manifests, identities and the artifact class",
    "procedures.tuning": "the tuning rounds: their files, runs, index, the records read back and verified, the summary "
                         "and the winner rule (RULE.md), one reading of the same records",
}
"""Modules above 400 lines, each with the reason it is one module (a new long module needs its reason here)."""


def test_no_module_is_long_without_a_recorded_reason():
    long = {m for m, p in modules().items() if len(p.read_text().splitlines()) > 400}
    assert long <= set(LONG_MODULES), f"modules above 400 lines without a reason in LONG_MODULES: {sorted(long - set(LONG_MODULES))}"
    analysis = {m: n for m, p in modules().items() if m.startswith("analysis.") and (n := len(p.read_text().splitlines())) > 600}
    assert analysis == {}, f"analysis modules above 600 lines (split by what they compute): {analysis}"


def test_the_analysis_is_read_from_the_protocol_not_switched_on_it():
    """No protocol switch in 07 or the analysis: a protocol is a declaration (``uarl.analysis.protocol.PROTOCOLS``)."""
    import re

    for p in [ROOT / "notebooks" / "07_results.py", *sorted((ROOT / "uarl" / "analysis").glob("*.py"))]:
        text = p.read_text()
        assert not re.search(r"registered_protocol|protocol ==", text), p


def test_the_study_procedures_stand_above_the_agent_and_the_analysis():
    """Tuning, the pilot, the probe and the deployment sweep live in uarl.procedures; nothing in uarl.rl or
    uarl.analysis imports them (the old uarl.rl names only say where they went)."""
    g = graph()
    for m, deps in g.items():
        if m.startswith(("rl", "analysis", "risk", "scenario", "imitation", "perception")):
            assert not any(d.startswith("procedures") for d in deps), f"{m} imports {sorted(d for d in deps if d.startswith('procedures'))}"
    for m in ("tuning", "pilot", "probe"):
        assert f"procedures.{m}" in g
        r = subprocess.run([sys.executable, "-m", f"uarl.rl.{m}"], capture_output=True, text=True, cwd=ROOT)
        assert r.returncode != 0 and f"python -m uarl.procedures.{m}" in r.stderr


REGISTRY_NAMES_MATCHED = {
    ("analysis/ledger.py", "mc_dropout"): "the Fig. 6 claim is about the paper's estimator: it reads that signal's row of the risk study",
    ("bench.py", "mc_dropout"): "the benchmark times the named estimators against each other",
    ("bench.py", "mc_dropout_fast"): "the benchmark times the named estimators against each other",
    ("procedures/tuning.py", "ddpg"): "RULE.md's tie-break prefers the paper's algorithm by name",
    ("pipeline.py", "perception"): "the perception network's artifact kind (what made it, how its weights hash), not the encoder",
    ("stages.py", "perception"): "the perception artifact among the runs' needs (an artifact's name), not the encoder",
    ("procedures/tuning.py", "perception"): "the perception artifact among the runs' needs (an artifact's name), not the encoder",
    ("readme.py", "perception"): "the README's older competence rows: tuning labels that name a perception configuration",
    ("procedures/risk_study.py", "ddpg"): "records from before the algorithm registry name no algorithm: DDPG, and only it leaves "
                               "torch's generator unseeded (the committed risk-study tables depend on that)",
}
"""Where a name of the estimator or algorithm registry is compared outside its registry, and why that is not
dispatch (a new name must declare what it does in its registry instead)."""


def _compared_names(path, names: set[str]) -> set[str]:
    """Registry names that ``path`` compares a value with (``==``, ``!=``, ``in`` a literal)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Compare):
            for side in (node.left, *node.comparators):
                elts = side.elts if isinstance(side, (ast.Tuple, ast.Set, ast.List)) else [side]
                found |= {e.value for e in elts if isinstance(e, ast.Constant) and e.value in names}
    return found


def test_no_registry_name_is_matched_outside_its_registry():
    from uarl.encoders import ENCODERS
    from uarl.risk.estimators import REGISTRY
    from uarl.rl.algos import ALGOS

    names = set(REGISTRY) | set(ALGOS) | set(ENCODERS)
    homes = {ROOT / "uarl" / "risk" / "estimators.py", ROOT / "uarl" / "rl" / "algos.py", ROOT / "uarl" / "encoders.py",
             ROOT / "uarl" / "algorithms.py"}
    found = {(str(p.relative_to(ROOT / "uarl")), n) for p in (ROOT / "uarl").rglob("*.py") if p not in homes
             for n in _compared_names(p, names)}
    assert found <= set(REGISTRY_NAMES_MATCHED), f"registry names matched outside their registry: {sorted(found - set(REGISTRY_NAMES_MATCHED))}"
    assert set(REGISTRY_NAMES_MATCHED) <= found, f"stale entries: {sorted(set(REGISTRY_NAMES_MATCHED) - found)}"


def test_the_registry_scan_finds_a_name_matched(tmp_path):
    p = tmp_path / "m.py"
    p.write_text("def f(e):\n    return e == 'oracle' or e in ('sac', 'other')\n")
    assert _compared_names(p, {"oracle", "sac", "ddpg"}) == {"oracle", "sac"}


HEAVY = {"torch", "stable_baselines3", "highway_env", "pygame", "matplotlib", "sklearn", "scipy", "pyarrow", "ray",
         "papermill", "jupytext", "nbformat", "nbclient", "rliable", "arch", "PIL", "imageio", "psutil"}
"""Libraries slow to import (or that pull the simulator, torch or a GUI in): a module that needs one may import it
inside the function that uses it, so that the analysis and the command-line tools stay light."""
LIGHT = {"numpy", "pandas", "yaml", "pydantic", "tqdm"}
LOCAL_LIGHT_IMPORTS = {
    ("config.py", "uarl.risk.estimators"): "the configuration validates names through the registry when asked, and "
                                           "loading it never imports the estimators",
    ("procedures/gate.py", "uarl.risk.estimators"): "inside the branch of a signal that has an estimator",
    ("bench.py", "uarl.paths"): "ROOT read when called (tests point it elsewhere)",
    ("records.py", "uarl.paths"): "ROOT read when called (tests point it elsewhere)",
    ("report.py", "uarl.paths"): "ROOT read when called (tests point it elsewhere)",
    ("bench.py", "uarl.precision"): "native_bf16 read when called (tests replace it)",
    ("rl/fanout.py", "uarl.precision"): "native_bf16 read when called (tests replace it)",
    ("artifacts.py", "dataclasses"): "inside a branch for dataclass values only",
    ("risk/estimators.py", "uarl"): "inside the branch that reads a committed calibration",
    ("rl/competence.py", "uarl.scenario.affordances"): "inside the branch of the privileged encoder",
    ("rl/train.py", "uarl.rl.competence"): "inside the branch of a run's final evaluation",
    ("bench.py", "uarl.perception"): "inside the perception benchmark",
    ("perception/__main__.py", "pandas"): "the command line answers --help before it imports anything",
    ("perception/__main__.py", "uarl.perception.model"): "the command line answers --help before it imports anything",
    ("perception/__main__.py", "uarl.stages"): "the command line answers --help before it imports anything",
}
"""The function-local imports of light modules, each with its reason (every other one sits at the module's top)."""


def _module_file(dotted: str):
    p = ROOT / dotted.replace(".", "/")
    return p / "__init__.py" if (p / "__init__.py").exists() else (p.with_suffix(".py") if p.with_suffix(".py").exists() else None)


def _heavy(dotted: str, seen: frozenset = frozenset()) -> bool:
    """Does importing ``dotted`` import a ``HEAVY`` library (through the top-level imports of uarl modules)?"""
    root = dotted.split(".")[0]
    if root != "uarl":
        return root in HEAVY or not (root in LIGHT or root in sys.stdlib_module_names or root == "__future__")
    f = _module_file(dotted)
    if f is None or dotted in seen:
        return f is None
    deps = {".".join(dotted.split(".")[:i]) for i in range(1, dotted.count(".") + 1)}
    for node in ast.parse(f.read_text()).body:
        if isinstance(node, ast.Import):
            deps |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            deps |= {node.module} | {f"{node.module}.{a.name}" for a in node.names if _module_file(f"{node.module}.{a.name}")}
    return any(_heavy(d, seen | {dotted}) for d in deps)


def test_function_local_imports_are_of_heavy_modules_or_have_their_reason():
    found = set()
    for p in (ROOT / "uarl").rglob("*.py"):
        tree, seen = ast.parse(p.read_text()), set()
        for f in ast.walk(tree):
            if not isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for node in ast.walk(f):
                if isinstance(node, (ast.Import, ast.ImportFrom)) and id(node) not in seen:
                    seen.add(id(node))
                    m = node.names[0].name if isinstance(node, ast.Import) else node.module
                    subs = [f"{m}.{a.name}" for a in node.names if _module_file(f"{m}.{a.name}")] if m.startswith("uarl") else []
                    if not (_heavy(m) or any(_heavy(s) for s in subs)):
                        found.add((str(p.relative_to(ROOT / "uarl")), m))
    assert found <= set(LOCAL_LIGHT_IMPORTS), f"light modules imported inside functions: {sorted(found - set(LOCAL_LIGHT_IMPORTS))}"
    assert set(LOCAL_LIGHT_IMPORTS) <= found, f"stale entries: {sorted(set(LOCAL_LIGHT_IMPORTS) - found)}"


def test_the_import_weigher_knows_light_from_heavy():
    assert _heavy("torch") and _heavy("uarl.scenario.sim") and _heavy("uarl.rl.ddpg")
    assert not _heavy("json") and not _heavy("pandas") and not _heavy("uarl.artifacts") and not _heavy("uarl.config")


def _reimported(tree) -> list[str]:
    """Names a function imports again that its module already imports at the top: the function's import makes the
    name local to all of it, so a use outside the importing branch raises UnboundLocalError."""
    top = {a.asname or a.name.split(".")[0] for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom)) for a in n.names}
    found = []
    for f in ast.walk(tree):
        if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef)):
            stack = list(f.body)
            while stack:
                n = stack.pop()
                if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef, ast.Lambda)):
                    continue
                if isinstance(n, (ast.Import, ast.ImportFrom)):
                    found += [f"{f.name}:{n.lineno} {a.asname or a.name}" for a in n.names if (a.asname or a.name.split(".")[0]) in top]
                stack.extend(ast.iter_child_nodes(n))
    return found


def test_no_function_imports_again_what_its_module_imports():
    found = {str(p.relative_to(ROOT)): r for p in (ROOT / "uarl").rglob("*.py") if (r := _reimported(ast.parse(p.read_text())))}
    assert found == {}, found
    bad = ast.parse("from uarl.rl import algos\ndef f(k):\n    if k:\n        from uarl.rl import algos\n    return algos\n")
    assert _reimported(bad) == ["f:4 algos"]


def test_every_encoder_declares_what_it_needs_and_every_declaration_resolves():
    from importlib import import_module

    from uarl import behaviour, config, encoders

    assert set(typing.get_args(config.AlgoConfig.model_fields["encoder"].annotation)) == set(encoders.ENCODERS)
    for e in encoders.ENCODERS.values():
        assert e.component in behaviour.COMPONENTS and set(e.components) <= set(behaviour.COMPONENTS), e.name
        assert set(e.needs) <= {"imitation", "perception"} and set(e.options) <= set(config.AlgoConfig.model_fields)
        if e.frozen:
            module, attr = e.frozen.split(":")
            owner, fn = attr.split(".")
            assert callable(getattr(getattr(import_module(module), owner), fn)), e.frozen
        assert not (e.simulator and not e.affordances) and not (e.image_policy and e.affordances)
    with pytest.raises(ValueError, match=r"algo.encoder='nope' is not an encoder; allowed: \['il_features'"):
        encoders.get("nope")


LADDER = {"scenario": 0, "imitation": 1, "perception": 1, "risk": 2, "rl": 3, "analysis": 4, "procedures": 5}
"""The packages in the paper's flow: each imports only those below it (or beside it, on one rung), never above;
the notebooks stand above them all."""


def _package_imports(path) -> set[str]:
    """The uarl sub-packages a module imports anywhere in it (function-level imports included)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        out |= {n.split(".")[1] for n in names if n.startswith("uarl.") and n.split(".")[1] in LADDER}
    return out


def test_the_packages_form_a_ladder():
    up = []
    for p in (ROOT / "uarl").rglob("*.py"):
        pkg = p.relative_to(ROOT / "uarl").parts[0]
        if pkg not in LADDER:
            continue
        up += [(str(p.relative_to(ROOT)), dep) for dep in _package_imports(p) if LADDER[dep] > LADDER[pkg]]
    assert not up, f"imports up the ladder {LADDER}: {sorted(up)}"


def test_the_ladder_scan_sees_a_function_level_import(tmp_path):
    p = tmp_path / "m.py"
    p.write_text("def f():\n    from uarl.rl.algos import get\n    import uarl.analysis.stats\n")
    assert _package_imports(p) == {"rl", "analysis"}


def test_the_mc_dropout_defaults_are_declared_once():
    """p 0.3 and N 20 (``uarl.imitation.MC_P``, ``MC_N``) are read, never written again, by every default that
    carries them: the configuration's, the estimators', the gate's and the benchmark's."""
    from uarl import bench, config
    from uarl.imitation import MC_N, MC_P
    from uarl.procedures.gate import SIGNALS
    from uarl.risk.estimators import REGISTRY

    assert (config.CalibrationConfig().p, config.CalibrationConfig().N) == (MC_P, MC_N)
    assert (config.Table1Config().fig3.p, config.Table1Config().fig3.N) == (MC_P, MC_N)
    for name in ("mc_dropout", "mc_dropout_fast"):
        params = REGISTRY[name].Params()
        assert (params.p, params.N) == (MC_P, MC_N), name
    assert SIGNALS["mc_dropout"] == {"p": MC_P, "N": MC_N} and bench.REFERENCE_AWARE["risk"]["params"] == SIGNALS["mc_dropout"]
    written = []
    for p in (ROOT / "uarl").rglob("*.py"):
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and node.target.id in ("p", "N") \
                    and isinstance(node.value, ast.Constant):
                written.append((str(p.relative_to(ROOT)), node.target.id, node.value.value))
    assert not written, f"MC-dropout defaults written as literals: {written}"
