"""The second edition's pilot: on-policy doses and the paired spread (uarl.procedures.pilot)."""

import math

import pandas as pd
import pytest
from helpers import il_artifacts, run_paths, tiny_study

from uarl import pipeline, records
from uarl.procedures import pilot
from uarl.rl import logs
from uarl.rl import train as rl


def _pilot(tmp_path, monkeypatch, text):
    (tmp_path / "rounds").mkdir(exist_ok=True)
    (tmp_path / "rounds" / "p.yaml").write_text(text)
    monkeypatch.setattr(pilot, "ROUNDS", tmp_path / "rounds")
    return "p"


@pytest.mark.parametrize("text, match", [
    ("profile: smoke\nseeds: [100]\nconditions: [constant]\n", r"seeds=\[100\]: give integer seeds >= 200"),
    ("profile: smoke\nseeds: [200]\nconditions: [nope]\n", r"conditions=\['nope'\]: give conditions of profile 'smoke'"),
    ("profile: smoke\nseeds: [200]\n", "keys profile, seeds, conditions"),
    ("profile: nope\nseeds: [200]\nconditions: [constant]\n", "profile='nope'"),
])
def test_a_bad_pilot_fails_before_training(tmp_path, monkeypatch, text, match):
    with pytest.raises(ValueError, match=match):
        pilot.load(_pilot(tmp_path, monkeypatch, text))


def test_the_pilot_measures_on_policy_doses_and_the_paired_spread(tmp_path, monkeypatch):
    name = _pilot(tmp_path, monkeypatch, "profile: smoke\nseeds: [200, 201, 202]\nconditions: [uncertainty_aware, constant]\n")
    il, cal = il_artifacts(tmp_path)
    conditions = [{"name": "uncertainty_aware", "l_risk": 0.05, "risk": {"estimator": "mc_dropout", "params": {"N": 4}}},
                  {"name": "constant", "l_risk": 0.05, "risk": {"estimator": "constant", "params": {"g": 0.2}}}]
    study = tiny_study(conditions=conditions, run={"total_steps": 160, "seeds": [200, 201, 202]}, results={"compare_to": "constant"},
                   algo={"learning_starts": 60, "encoder": "il_features"})
    runs = []
    for s in rl.specs(study, run_paths(tmp_path), il, cal):
        rl.run(s, threads=1)
        runs.append(pipeline.RunSpec(s.study, s.condition, s.seed, s.artifact, s.input_dirs, tmp_path / "records"))
        records.export(runs[-1])
    monkeypatch.setattr(pilot, "recorded_specs", lambda spec: runs)
    per_cond, pairs = pilot.summary(name)
    c = per_cond.set_index("condition")
    assert c.loc["constant", "on_policy_g"] == pytest.approx(0.2) and c.loc["constant", "seeds"] == 3
    aware = [r for r in runs if r.condition.name == "uncertainty_aware"]
    steps = logs.load_steps(aware)
    late = steps[(steps["step"] > 60) & steps["scored"]]
    per_seed = late.groupby("seed")["g"].mean()
    assert c.loc["uncertainty_aware", "on_policy_g"] == pytest.approx(per_seed.mean(), rel=1e-5)
    [pair] = pairs.to_dict("records")
    assert pair["paired_seeds"] <= 3 and (math.isnan(pair["sd_log_ratio"]) or pair["sd_log_ratio"] >= 0)


def test_the_pilot_suggests_matched_doses_and_a_floored_spread():
    from uarl import config

    study = config.load("smoke", {"conditions": [
        {"name": "baseline", "role": "control"},
        {"name": "uncertainty_aware", "l_risk": 0.02, "risk": {"estimator": "mc_dropout"}, "role": "treatment"},
        {"name": "constant", "l_risk": 0.02, "risk": {"estimator": "constant", "params": {"g": 0.09}}, "role": "dose"},
        {"name": "oracle", "l_risk": 0.02, "risk": {"estimator": "oracle", "params": {"gain": 2.0}}, "role": "positive_control"}]})
    per_cond = pd.DataFrame({"condition": ["uncertainty_aware", "constant", "oracle"], "on_policy_g": [0.08, 0.09, 0.04]})
    pairs = pd.DataFrame({"a": ["uncertainty_aware"], "b": ["constant"], "sd_log_ratio": [0.3]})
    s = pilot.suggest(per_cond, pairs, study)
    assert s["constant_g"] == pytest.approx(0.08) and s["oracle_gain"] == pytest.approx(2.0 * 0.08 / 0.04)
    assert s["pilot_sd_log_ratio"] == pytest.approx(0.3) and s["sd_source"] == "pilot"
    s = pilot.suggest(per_cond, pairs.assign(sd_log_ratio=[0.05]), study)
    assert s["pilot_sd_log_ratio"] == pilot.FIRST_STUDY_SD and s["pilot_sd"] == pytest.approx(0.05)
    s = pilot.suggest(per_cond.iloc[:1], pairs.iloc[:0], study)  # one seed of the aware agent only
    assert s["constant_g"] == pytest.approx(0.08) and "oracle_gain" not in s and s["pilot_sd_log_ratio"] == pilot.FIRST_STUDY_SD
