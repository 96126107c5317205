"""Tuning rounds: the baseline only, seeds disjoint from the study's, every run recorded and summarised."""

import shutil

import pandas as pd
import pytest
from helpers import il_artifacts, run_paths, tiny_study

from uarl import artifacts, pipeline, records
from uarl.rl import train as rl
from uarl.procedures import tuning


def _round(tmp_path, monkeypatch, text: str) -> str:
    rounds = tmp_path / "rounds"
    rounds.mkdir(exist_ok=True)
    (rounds / "r.yaml").write_text(text)
    monkeypatch.setattr(tuning, "ROUNDS", rounds)
    return "r"


def test_a_round_runs_the_baseline_only_on_seeds_disjoint_from_the_study(tmp_path, monkeypatch):
    name = _round(tmp_path, monkeypatch, "seeds: [100, 101]\noverrides: {run.eval_episodes_per_map: 2}\n"
                                         "configs:\n  - {name: a, overrides: {}}\n  - {name: b, overrides: {algo.name: sac}}\n")
    spec = tuning.load_round(name)
    for cfg in spec["configs"]:
        s = tuning.study_of(spec, cfg)
        assert [c.name for c in s.conditions] == ["baseline"] and s.run.seeds == (100, 101)
        assert s.run.eval_episodes_per_map == 2
    assert tuning.study_of(spec, spec["configs"][1]).algo.name == "sac"


@pytest.mark.parametrize("text, match", [
    ("seeds: [5]\nconfigs:\n  - {name: a}\n", r"seeds=\[5\]: give integer seeds >= 100"),
    ("seeds: [100]\nconfigs:\n  - {name: a}\n  - {name: a}\n", "unique name"),
    ("seeds: [100]\nconfigs:\n  - {name: a, overrides: {conditions: []}}\n", "cannot be overridden"),
    ("seeds: [100]\nconfigs:\n  - {name: a, overrides: {algo.gama: 0.9}}\n", r"config 'a'.*'algo\.gama' is not a parameter"),
    ("seeds: [100]\nconfigs:\n  - {name: a, overrides: {}, extra: 1}\n", "keys name and overrides only"),
])
def test_a_bad_round_fails_before_any_training(tmp_path, monkeypatch, text, match):
    with pytest.raises(ValueError, match=match):
        tuning.load_round(_round(tmp_path, monkeypatch, text))
    with pytest.raises(ValueError, match="round='nope'"):
        tuning.load_round("nope")


def test_the_summary_scores_each_configuration_from_its_recorded_evaluations(tmp_path, monkeypatch):
    il, cal = il_artifacts(tmp_path)
    monkeypatch.setattr(tuning, "RUNS", tmp_path / "runs")
    monkeypatch.setattr(tuning, "INDEX", tmp_path / "index.csv")
    named = []
    for cfg, algo in (("ddpg_small", "ddpg"), ("td3_small", "td3")):
        study = tiny_study(algo={"encoder": "il_features", "name": algo}, conditions=[{"name": "baseline"}],
                       run={"total_steps": 120, "eval_episodes_per_map": 1, "seeds": [100, 101]})
        for s in rl.specs(study, run_paths(tmp_path / cfg), il, cal):
            rl.run(s, threads=1)
            records.export(pipeline.RunSpec(s.study, s.condition, s.seed, s.artifact, s.input_dirs, tuning.RUNS))
            named.append((cfg, s))
    tuning.write_index("r1", named)
    table, per_run = tuning.summary()
    assert list(table["config"]) == ["ddpg_small", "td3_small"] and list(table["seeds"]) == [2, 2]
    assert list(table["algo"]) == ["ddpg", "td3"]
    for cfg in ("ddpg_small", "td3_small"):
        ev = pd.concat(pd.read_csv(tuning.RUNS / s.artifact.dir.name / "evaluation.csv") for c, s in named if c == cfg)
        ev = ev.assign(seed=[s.seed for c, s in named if c == cfg for _ in range(3)])  # 3 maps, 1 episode each
        per_seed = ev[ev["map"].isin(["track", "oval"])]
        want = per_seed.groupby(["seed", "map"])["limit"].mean().groupby("seed").min().mean()
        assert table.set_index("config").loc[cfg, "score"] == pytest.approx(want)
    assert set(per_run["config"]) == {"ddpg_small", "td3_small"} and len(per_run) == 4
    # a configuration's runs pool across rounds when only the seed differs (a confirmation round)
    labels = {d.name: label for label, d in tuning.evaluation_sources()}
    assert {labels[s.artifact.dir.name] for c, s in named if c == "ddpg_small"} == {"tuning ddpg_small (ddpg)"}
    assert {labels[s.artifact.dir.name] for c, s in named if c == "td3_small"} == {"tuning td3_small (td3)"}
    # what training cost, per run: every training episode, its collisions and off-road ends, their impact speed
    for _, r in per_run.iterrows():
        d = tuning.RUNS / next(s.artifact.dir.name for c, s in named if c == r["config"] and s.seed == r["seed"])
        ep = pd.read_csv(d / "episodes.csv")
        assert r["train_episodes"] == len(ep) and r["train_collisions"] == (ep["termination"] == "collision").sum()
        assert r["train_off_road"] == (ep["termination"] == "off_road").sum()
    # a policy is verified against its record before it drives
    from uarl.procedures import deployment

    spec1 = named[2][1]
    rec = tuning.RUNS / spec1.artifact.dir.name
    assert deployment.policy_of(spec1, "td3_small", rec).name == "td3_small seed 100"
    pol = (rec / rl.POLICY).read_bytes()
    (rec / rl.POLICY).write_bytes(pol[:100] + bytes([pol[100] ^ 1]) + pol[101:])
    with pytest.raises(artifacts.ArtifactError, match="policy.pt"):
        deployment.policy_of(spec1, "td3_small", rec)
    (rec / rl.POLICY).write_bytes(pol)
    # a record that no longer verifies, or is gone, is an error naming it; --interim leaves it out, saying so
    victim = tuning.RUNS / named[0][1].artifact.dir.name / "episodes.csv"
    good = victim.read_bytes()
    victim.write_bytes(good[:-2] + bytes([good[-2] ^ 1]) + good[-1:])
    for read in (tuning.summary, tuning.evaluation_sources, lambda: tuning.learning_curves(out=tmp_path / "c.png")):
        with pytest.raises(artifacts.ArtifactError, match=f"{named[0][1].artifact.dir.name}.*ddpg_small, seed 100"):
            read()
    assert tuning.main(["summary"]) == 2
    table, _ = tuning.summary(interim=True)
    assert table.set_index("config").loc["ddpg_small", "seeds"] == 1 and len(table.attrs["missing"]) == 1
    monkeypatch.setattr(tuning, "TUNING", tmp_path)
    tuning.write_summary(interim=True)
    assert (tmp_path / "summary.md").read_text().startswith("**INTERIM**: 1 run(s)")
    assert tuning.learning_curves(out=tmp_path / "curves.png", interim=True).stat().st_size > 1000
    shutil.rmtree(victim.parent)
    with pytest.raises(artifacts.ArtifactError, match=named[0][1].artifact.dir.name):
        tuning.summary()
    # a later round that keeps a configuration as its reference names the same runs: each counted once
    tuning.write_index("r2", [(c, s) for c, s in named if c == "td3_small"])
    sources = [d.name for _, d in tuning.evaluation_sources(interim=True)]
    assert len(sources) == len(set(sources)) == 3  # the victim's record is gone


def test_the_winner_rule_as_written():
    t = pd.DataFrame([
        {"round": "r", "config": "a", "algo": "sac", "seeds": 3, "score": 0.50, "train_off_road_rate_max": 0.4, "cpu_ms_per_transition": 30.0},
        {"round": "r", "config": "b", "algo": "ddpg", "seeds": 3, "score": 0.47, "train_off_road_rate_max": 0.4, "cpu_ms_per_transition": 16.0},
        {"round": "r", "config": "c", "algo": "td3", "seeds": 3, "score": 0.46, "train_off_road_rate_max": 0.2, "cpu_ms_per_transition": 24.0},
        {"round": "r", "config": "d", "algo": "ddpg", "seeds": 2, "score": 0.90, "train_off_road_rate_max": 0.0, "cpu_ms_per_transition": 10.0},
        {"round": "r", "config": "e", "algo": "ddpg", "seeds": 3, "score": 0.30, "train_off_road_rate_max": 0.0, "cpu_ms_per_transition": 10.0},
    ])
    w = tuning.winner(t, "r")  # d has too few seeds; a, b, c tie (within 0.05 of 0.50); c has the lowest off-road
    assert w["config"] == "c" and sorted(w["tied"]) == ["a", "b"]
    t.loc[t["config"] == "c", "train_off_road_rate_max"] = 0.4  # now a, b, c equal off-road: DDPG (b) wins
    assert tuning.winner(t, "r")["config"] == "b"
    with pytest.raises(ValueError, match="no configuration with at least 3"):
        tuning.winner(t, "other")


def test_the_paper_profile_runs_the_agent_the_tuning_chose():
    """results/tuning/chosen.yaml names a round's configuration; the second edition's baseline on a tuning
    seed is that configuration's recorded run, key for key (computed from the committed records alone, so
    the study cannot drift from the tuned agent). The study adds common random numbers (how paired runs
    draw their random streams, not the agent): with them off, its baseline is the tuned run itself."""
    import yaml

    from uarl import config, records
    from uarl.procedures import tuning

    chosen = yaml.safe_load((tuning.TUNING / "chosen.yaml").read_text())
    round_name, config_name = chosen["config"].split("/")
    index = pd.read_csv(tuning.INDEX)
    mine = index[(index["round"] == round_name) & (index["config"] == config_name)]
    seed = int(mine["seed"].iloc[0])
    only_baseline = {"run.seeds": [seed], "conditions": [{"name": "baseline", "role": "control"}],
                     "results.primary_treatment": None, "results.primary_controls": [],
                     "risk_study.policy_conditions": ["baseline"], "risk_study.policy_seeds": [seed],
                     "run.common_random_numbers": False}

    def paper(overrides):  # the paper profile's parameters with one condition (its prereg, not an override's, edited)
        spec = yaml.safe_load((config.PARAMS / "paper.yaml").read_text())
        spec["prereg"] = {**spec.get("prereg", {}), "secondary": []}
        for name, value in overrides.items():
            config.set_dotted(spec, name, value, "test")
        return config.validate(spec, "paper.yaml, one condition")

    assert config.load("paper").run.common_random_numbers  # the study's own runs pair their streams
    study = paper(only_baseline)
    [spec] = records.recorded_specs(study, tuning.tuning_paths(False))  # raises unless its record is there
    assert spec.artifact.dir.name == mine[mine["seed"] == seed]["run"].iloc[0]
    other = paper({**only_baseline, "algo.gamma": 0.99})  # another agent is not that run
    with pytest.raises(Exception, match="no committed record"):
        records.recorded_specs(other, tuning.tuning_paths(False))


def test_a_name_several_rounds_give_to_other_policies_is_labelled_by_the_first_round_of_each():
    found = [("drive5", "demo", "ddpg", "A", None, False), ("confirm_drive5", "demo", "ddpg", "A", None, False),
             ("drive6", "demo", "ddpg", "B", None, False), ("drive1", "scratch", "sac", "C", None, False),
             ("confirm1", "scratch", "sac", "C", None, False), ("ref", "priv", "ddpg", "D", None, True)]
    assert tuning.source_labels(found) == [
        "tuning drive5/demo (ddpg)", "tuning drive5/demo (ddpg)",  # a confirmation pools with what it confirms
        "tuning drive6/demo (ddpg)",  # the same name, another perception network: apart
        "tuning scratch (sac)", "tuning scratch (sac)", "reference, privileged state: priv (ddpg)"]
