"""The package's architecture: no import cycles (module level or inside functions), and the analysis
imports neither the simulator nor pygame."""

import ast
import subprocess
import sys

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
        if isinstance(node, ast.ImportFrom) and node.module:
            if node.module == "uarl":
                out |= {a.name for a in node.names}
            elif node.module.startswith("uarl."):
                out.add(node.module.split(".")[1])
        elif isinstance(node, ast.Import):
            out |= {a.name.split(".")[1] for a in node.names if a.name.startswith("uarl.")}
    return out


def graph() -> dict[str, set[str]]:
    mods = {p.stem: p for p in (ROOT / "uarl").glob("*.py") if p.stem != "__init__"}
    return {m: (_imports(p) & set(mods)) - {m} for m, p in mods.items()}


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
    code = ("import sys; import uarl, uarl.study, uarl.claims, uarl.logs, uarl.records, uarl.config, uarl.stages; "
            "print(sorted(m for m in ('pygame', 'highway_env', 'uarl.sim', 'torch', 'stable_baselines3') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


def test_the_env_is_registered_by_importing_uarl_and_loads_the_simulator_on_make():
    code = ("import sys, gymnasium as gym, uarl; assert 'highway_env' not in sys.modules; "
            "env = gym.make('uarl/Town-v0', disable_env_checker=True); print(env.reset(seed=0)[0]['image'].shape)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "(3, 64, 64)"
