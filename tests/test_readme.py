"""The README's result blocks are generated from figures/ and checked against them."""


import numpy as np
import pandas as pd
import pytest

from uarl import artifacts, readme
from uarl.analysis import answer, dose, effects, ledger, metrics
from test_analysis import _conditions


def _figures(tmp_path, aware=7.0):
    rng = np.random.default_rng(0)
    rows = []
    for c, mu in (("baseline", 10), ("aware", aware), ("constant", 8), ("constant_high", 6), ("aware_high", 5)):
        for seed in range(10):
            rows.append({"condition": c, "seed": seed, "window": "all", **{m: mu + rng.normal(0, 0.2) for m in metrics.METRICS}})
    per_seed = pd.DataFrame(rows)
    summary = effects.summary(per_seed, "all", n_boot=200)
    comp = effects.comparisons(per_seed, [("aware", "baseline"), ("aware", "constant")], "all", n_boot=200)
    artifacts.write_table(effects.headline(summary, comp, _conditions(), "baseline"), tmp_path, "headline")
    ledger.write(ledger.headline_claims(comp, "aware", "constant", "figures/study_comparisons.csv"), tmp_path)
    front = dose.frontier(per_seed, ["aware"], ["baseline", "constant", "constant_high"], n_boot=200)
    (tmp_path / "answer.md").write_text("# answer\n\n" + "\n".join(f"- {x}" for x in answer.exploratory_lines(
        comp, front, "aware", ["constant", "baseline"]).splitlines()) + "\n")
    artifacts.write_table(metrics.cost([{"name": "a", "params": {"condition": {"name": "aware"}}, "seconds": 7200, "steps": 10,
                                    "cpu_ms_per_transition": 40.0, "git_commit": "abc1234",
                                    "machine": {"cpu": "CPU", "cores": 2}}]), tmp_path, "study_cost")
    pd.DataFrame({"condition": ["aware", "baseline"], "seed": [0, 0], "ratio_to_random": [5.0, 2.5],
                  "random_mean_distance": [20.0, 20.0], "learned_to_drive": [True, False]}).to_csv(tmp_path / "study_learned.csv")
    artifacts.write_json(tmp_path / "manifest.json", {"scale": "paper profile: 10 seeds x 20,000 DDPG steps per condition",
                                                      "params": {"run": {"seeds": list(range(10))}},
                                                      "git_commit": "def5678" + "0" * 33, "read_from": "records"})
    return tmp_path


README = "# x\n\n<!-- uarl:answer -->\nold\n<!-- /uarl:answer -->\n\ntext\n\n<!-- uarl:headline -->\n<!-- /uarl:headline -->\n" \
         "<!-- uarl:claims -->\n<!-- /uarl:claims -->\n<!-- uarl:scale -->\n<!-- /uarl:scale -->\n"


def test_blocks_are_rendered_from_the_figures_and_staleness_is_caught(tmp_path):
    figs = _figures(tmp_path / "figures")
    path = tmp_path / "README.md"
    path.write_text(README)
    assert sorted(readme.stale_blocks(path, figs)) == ["answer", "claims", "headline", "scale"]
    assert readme.main(["--readme", str(path), "--figures", str(figs)]) == 0
    text = path.read_text()
    assert readme.stale_blocks(path, figs) == [] and readme.main(["--check", "--readme", str(path), "--figures", str(figs)]) == 0
    assert "text" in text and "old" not in text  # only the blocks change
    h = pd.read_csv(figs / "headline.csv").set_index("condition")
    assert f"| `aware` | 0.02 | 10 | {h.loc['aware', 'mean_collision_speed']:.2f} [" in text
    assert "vs constant" in text and "EXCLUDES" in text and "2.0 h of wall time" in text and "**reproduced**" in text
    assert "1 of 2 runs learned to drive" in text and "failed: baseline seed 0" in text
    _figures(figs, aware=9.0)  # new results: the README is now out of date
    assert "headline" in readme.stale_blocks(path, figs)
    assert readme.main(["--check", "--readme", str(path), "--figures", str(figs)]) == 1


def test_an_unknown_block_is_an_error(tmp_path):
    path = tmp_path / "README.md"
    path.write_text("<!-- uarl:headlines -->\n<!-- /uarl:headlines -->\n")
    with pytest.raises(ValueError, match="headlines"):
        readme.stale_blocks(path, tmp_path)


def test_the_committed_readme_agrees_with_the_committed_figures():
    """Every generated block of every document is today's, and each block lives where the front door puts it:
    the README the claims, who drives and the status; each study's results folder its own answer."""
    where = {"README.md": {"claims", "drive", "progress"}, "results/paper/README.md": {"answer", "scale"},
             "results/paper_sac/README.md": {"answer_sac"}, "results/tuning/README.md": {"competence", "tuning", "algorithms"},
             "results/v1/README.md": {"headline"}}
    assert set(where) == set(readme.DOCUMENTS) and set().union(*where.values()) == set(readme.BLOCKS)
    for doc, blocks in where.items():
        path = readme.ROOT / doc
        assert {m.group("name") for m in readme.BLOCK.finditer(path.read_text())} == blocks, doc
        figures = readme.ROOT / readme.DOCUMENTS[doc] if readme.DOCUMENTS[doc] else readme.lead_figures()
        assert readme.stale_blocks(path, figures) == [], doc


def test_the_readme_is_a_front_door_whose_links_resolve():
    """At most 150 lines, no issue numbers a newcomer cannot follow, and every relative link of the README,
    the results folders' READMEs and docs/ points at a file or folder of the repository."""
    import re

    text = (readme.ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 150
    assert not re.search(r"issue \d", text, flags=re.I)
    for f in [*sorted((readme.ROOT / "docs").glob("*.md")), *sorted((readme.ROOT / "notebooks").glob("*.py"))]:
        assert not re.search(r"issue[ -]#?\d", f.read_text(), flags=re.I), f"{f}: an issue number a newcomer cannot follow"
    for f in sorted((readme.ROOT / "notebooks").glob("*.py")):  # a markdown line that starts with ">" renders as a quotation
        assert not re.search(r"^# >", f.read_text(), flags=re.M), f"{f}: a narrative line starts with '>'"
    docs = [readme.ROOT / "README.md", *sorted((readme.ROOT / "results").glob("*/README.md")), *sorted((readme.ROOT / "docs").glob("*.md"))]
    for doc in docs:
        for link in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", doc.read_text()):
            if "://" in link:
                continue
            assert (doc.parent / link).exists(), f"{doc}: link {link} does not resolve"
    assert all((d / "README.md").exists() for d in (readme.ROOT / "results").iterdir() if d.is_dir())


def test_an_interim_second_edition_answer_does_not_take_the_lead(tmp_path):
    """`make figures` while the second edition runs writes an interim figures/answer.md: the README keeps
    leading with the first study until every condition has its pre-registered seeds."""
    from uarl.analysis.answer import INTERIM

    (tmp_path / "figures").mkdir()
    first = tmp_path / "results" / "v1" / "figures"
    assert readme.lead_figures(tmp_path) == first  # no second-edition answer
    answer = tmp_path / "figures" / "answer.md"
    answer.write_text(f"# answer\n\n- protocol: ok\n{INTERIM} fewer seeds than pre-registered (aware 3 of 40)\n")
    assert readme.lead_figures(tmp_path) == first
    answer.write_text("# answer\n\n- protocol: ok\n- primary: ...\n")
    assert readme.lead_figures(tmp_path) == tmp_path / "figures"


def test_the_scale_line_names_the_seeds_of_every_condition(tmp_path):
    figs = _figures(tmp_path / "figures")
    assert metrics.seeds_phrase([10, 10]) == "10 seeds" and metrics.seeds_phrase([10, 40, 10]) == "10-40 seeds"
    assert "(seeds 0-9)" in readme.scale_block(figs)
    man = artifacts.read_json(figs / "manifest.json")
    man["params"]["conditions"] = [{"name": "aware", "seeds": list(range(40))}, {"name": "baseline", "seeds": None}]
    artifacts.write_json(figs / "manifest.json", man)
    assert "(seeds 0-39)" in readme.scale_block(figs)  # a condition with more seeds than run.seeds


def test_the_second_algorithm_answer_shows_only_once_final(tmp_path):
    """The SAC block: where it stands while its runs train (an interim answer from `make figures` changes
    nothing), its primary comparison and positive control once every condition has its seeds."""
    from uarl import config
    from uarl.analysis.answer import INTERIM

    study = config.load(readme.SECOND_ALGORITHM)
    total = sum(len(study.seeds_of(c)) for c in study.conditions)
    waiting = readme.second_answer_block(tmp_path, root=tmp_path)
    assert waiting.startswith(f"- not final: 0 of the {total} pre-registered SAC runs")
    for name in ("baseline_seed0-aa", "constant_seed0-bb"):
        (tmp_path / "results" / readme.SECOND_ALGORITHM / "runs" / name).mkdir(parents=True)
        (tmp_path / "results" / readme.SECOND_ALGORITHM / "runs" / name / "manifest.json").write_text("{}")
    figs = tmp_path / study.figures_dir
    figs.mkdir(parents=True)
    answer = figs / "answer.md"
    answer.write_text(f"# answer\n\n- protocol: ok\n{INTERIM} fewer seeds than pre-registered\n\n## Primary comparison\n\n- +3% interim\n")
    block = readme.second_answer_block(tmp_path, root=tmp_path)
    assert block.startswith(f"- not final: 2 of the {total}") and "+3% interim" not in block
    answer.write_text("# answer\n\n- protocol: ok\n\n## Primary comparison\n\n- +3% final\n\n## Secondary tests\n\n- x\n- y\n")
    block = readme.second_answer_block(tmp_path, root=tmp_path)
    assert "- +3% final" in block and "- protocol: ok" in block and "2 more" in block and "not final" not in block


def test_the_remaining_time_reads_in_minutes_under_an_hour():
    assert readme.about(0.27) == "about 16 min"
    assert readme.about(0.001) == "about 1 min"  # something remains: never "about 0"
    assert readme.about(2.345) == "about 2.3 h"
    assert readme.about(41.6) == "about 42 h"


def test_the_results_readmes_name_every_resumed_record_with_its_step():
    """results/paper(_sac)/README.md list the second edition's records that were resumed before resumes were
    exact: exactly those whose manifest has a resumed_from, each with that step."""
    import json
    import re

    for profile in ("paper", "paper_sac"):
        text = (readme.ROOT / "results" / profile / "README.md").read_text()
        section = text[text.index("## Resumed records"):]
        listed = {m.group(1): int(m.group(2).replace(",", "")) for m in
                  re.finditer(r"([a-z_]+_seed\d+) \((?:from )?([\d,]+)\)", section)}
        resumed = {}
        for m in (readme.ROOT / "results" / profile / "runs").glob("*/manifest.json"):
            man = json.loads(m.read_text())
            if man.get("resumed_from") is not None:
                resumed[m.parent.name.rsplit("-", 1)[0]] = man["resumed_from"]
        assert listed == resumed, profile


def test_the_readme_shows_the_best_perception_agent_of_each_algorithm():
    import pandas as pd

    from uarl import readme

    t = pd.DataFrame([
        {"round": "a", "config": "p1", "algo": "ddpg", "encoder": "perception", "seeds": 3, "rule": 2, "score": 0.5},
        {"round": "b", "config": "p2", "algo": "ddpg", "encoder": "perception", "seeds": 3, "rule": 2, "score": 0.6},
        {"round": "b", "config": "p3", "algo": "ddpg", "encoder": "perception", "seeds": 2, "rule": 2, "score": 0.9},
        {"round": "b", "config": "s1", "algo": "sac", "encoder": "perception", "seeds": 3, "rule": 2, "score": 0.2},
        {"round": "b", "config": "x", "algo": "sac", "encoder": "privileged", "seeds": 3, "rule": 2, "score": 0.9},
    ])
    # p3 has too few seeds; the privileged one is a reference; each as its name or, where several rounds give the
    # name to other parameters, as round/name (uarl.procedures.tuning.evaluation_sources)
    assert readme.best_perception(t) == ["p2", "b/p2", "s1", "b/s1"]
    assert readme._drives("tuning b/p2 (ddpg)", readme.best_perception(t)) and not readme._drives("tuning a/p2 (ddpg)", ["p2", "b/p2"])
    assert readme._drives("tuning p2 (ddpg)", ["p2"]) and not readme._drives("tuning p1 (ddpg)", ["p2"])
    assert readme._drives("expert", []) and readme._drives("reference, privileged state: x (sac)", ["x"])
    assert readme._drives("tuning clone_perception_lane_view (ddpg)", []) and not readme._drives("reference, privileged state: y (sac)", [])
