"""Smoke execution of every notebook, in order, at tiny scale (params/smoke.yaml)."""

import pytest

from uarl.notebook import notebook_names, run
from uarl.paths import paths

EXPECTED = {
    "01_data": ["fig2_steering_distribution.png", "fig2_steering_distribution.pdf", "camera_frames.png", "expert_statistics.md"],
    "02_imitation": ["il_training_curves.png", "il_predicted_vs_true.png", "il_metrics.md"],
    "03_mc_dropout": ["table1_mc_dropout.csv", "table1_mc_dropout.md", "fig3_uncertainty_demo.png", "fig3_uncertainty_demo.pdf"],
    "04_risk_signals": ["risk_signal.csv", "risk_signal.md", "risk_signal_gain.md", "fig_risk_signal_roc.png"],
    "05_train": ["study_runs.md", "study_runs.csv"],
    "07_results": ["fig4_collision_speed.png", "fig4_collision_speed.pdf", "headline.csv", "headline.md", "fig_tradeoff.png",
                   "fig_speed_bins.png", "study_comparisons.csv", "study_per_seed.csv", "study_flatness.md", "claims.md",
                   "fig6_variance_states.png", "fig5_variance_episode.png", "learning_curves.png", "study_frontier.csv", "answer.md", "study_cost.csv", "study_learned.csv", "manifest.json",
                   # the registered analyses (results.protocol: registered)
                   "dose_model.csv", "positive_control.md", "positive_control.csv", "deployment.csv", "deployment_per_seed.csv",
                   "mechanism.csv", "mechanism_per_seed.csv", "on_policy_dose.csv", "secondary.md"],
    "06_policy_signals": ["risk_signal_policies.csv", "risk_signal_policies.md"],
    "08_competence": ["competence.csv", "competence.md", "competence.png",
                      # the deployment gate on one final policy (gate.max_policies: 1)
                      "gate.csv", "gate_pooled.md", "gate_vs_speed.md", "gate.png"],
}


@pytest.mark.parametrize("name", notebook_names())
def test_notebook_runs_at_smoke_scale(name):
    out = run(name, "smoke", log_output=False)
    assert out.exists()
    figures = paths("smoke").figures
    for f in EXPECTED[name]:
        assert (figures / f).stat().st_size > (300 if f.endswith((".png", ".pdf")) else 100), f
    import json

    record = json.loads((figures / "manifests" / f"{name}.json").read_text())  # what this run wrote, with hashes
    assert set(EXPECTED[name]) <= set(record["figures"]) and record["notebook"] == name and record["git_commit"]
    if name == "08_competence":  # every signal (the smoke dataset is here), read on one ungated drive
        import pandas as pd

        from uarl.procedures.gate import SIGNALS

        g = pd.read_csv(figures / "gate.csv")
        assert set(g["signal"]) == set(SIGNALS) and g["policy"].nunique() == 1
        assert g.loc[g["share"] == 0, ["km", "damage", "steps"]].nunique().max() == 1
        assert (g.loc[(g["signal"] == "speed") & (g["share"] > 0), "fired"] > 0).all()
    if name == "07_results":  # the smoke scenario collides, so every figure path runs
        assert list((figures / "animations").glob("*.gif")), "no animation at smoke scale"


@pytest.mark.parametrize("algo", ["td3", "sac"])
def test_05_trains_the_study_with_another_algorithm(algo):
    """``-p algo.name td3`` / ``sac`` at smoke scale: the runs train, evaluate and are recorded under that algorithm."""
    import json

    conditions = [{"name": "baseline", "role": "control"},
                  {"name": "uncertainty_aware", "l_risk": 0.02, "risk": {"estimator": "mc_dropout", "params": {"N": 4}},
                   "role": "treatment"},
                  {"name": "constant", "l_risk": 0.02, "risk": {"estimator": "constant"}, "role": "dose"}]
    overrides = {"algo.name": algo, "algo.previous_action": True, "run.seeds": [0], "conditions": conditions,
                 "risk_study.policy_seeds": [0]}
    out = run("05_train", "smoke", overrides, log_output=False)
    assert out.name.startswith("05_train.p-")
    P = paths("smoke")
    manifests = [json.loads(m.read_text()) for m in P.rl.glob("*/manifest.json")]
    from uarl.stages import Stages

    keys = {r.artifact.key for r in Stages("smoke", overrides).runs}  # this study's runs (a build may hold older ones)
    mine = [m for m in manifests if m["params"]["ddpg"].get("name") == algo and m["key"] in keys]
    assert sorted(m["params"]["condition"]["name"] for m in mine) == ["baseline", "constant", "uncertainty_aware"]
    assert all(f"algo.{algo}" in m["behaviour"] and "evaluation.csv" in m["files"] for m in mine)
    for m in mine:  # each recorded, with its evaluation
        [record] = P.records.glob(f"*-{m['key']}")
        assert (record / "evaluation.csv").exists()
    assert not (P.notebooks / "05_train.ipynb").exists()  # the -p run withdrew make's stamp ...
    run("05_train", "smoke", log_output=False)  # ... which the profile's own run (every run reused) writes again
    assert (P.notebooks / "05_train.ipynb").exists()


def test_an_old_notebook_name_names_the_new_one():
    with pytest.raises(FileNotFoundError, match="notebook='05_ddpg' is now '05_train'"):
        run("05_ddpg", "smoke")


def test_unknown_profile_fails_fast():
    from uarl.config import ConfigError

    with pytest.raises(ConfigError, match="profile='nope'"):
        run("01_data", "nope")


def test_risk_signal_table_has_every_signal_outcome_and_horizon():
    import pandas as pd

    from uarl.config import load

    t = pd.read_csv(paths("smoke").figures / "risk_signal.csv")
    assert list(t.columns[:8]) == ["signal", "outcome", "k", "auroc", "auroc_lo", "auroc_hi", "auprc", "ms_per_state"]
    rs = load("smoke").risk_study
    signals = {s.estimator for s in rs.signals} | {"speed", "gap", "ttc", "lateral_offset"}
    assert set(t["signal"]) == signals and set(t["outcome"]) == {"collision", "off_road"} and set(t["k"]) == set(rs.horizons)
    assert (t.loc[t["signal"] == "mc_dropout", "ms_per_state"] > 0).all()


def test_smoke_runs_drive_only_training_maps():
    import json

    from uarl.config import load

    study = load("smoke")
    manifests = list((paths("smoke").rl).glob("*/manifest.json"))
    assert len(manifests) >= len(study.conditions)
    for m in manifests:
        maps = json.loads(m.read_text())["env_maps"]
        assert study.env.heldout_map not in maps and set(maps) == set(study.env.train_maps)


def test_table1_has_the_three_paper_configs():
    import pandas as pd

    t = pd.read_csv(paths("smoke").figures / "table1_mc_dropout.csv")
    assert list(zip(t["p_dropout"], t["N"])) == [(0.2, 10), (0.3, 20), (0.4, 20)]
    assert {"NLL_paper_formula", "NLL_gaussian", "MSE", "L1", "paper_NLL", "paper_MSE", "paper_L1"} <= set(t.columns)
    assert t["mean_variance"].is_monotonic_increasing  # more dropout, more variance


def test_headline_has_every_condition_with_its_comparisons():
    import pandas as pd

    from uarl.config import load

    study = load("smoke")
    h = pd.read_csv(paths("smoke").figures / "headline.csv", index_col=0)
    assert list(h.index) == [c.name for c in study.conditions]
    assert (h["seeds"] == len(study.run.seeds)).all()
    assert {"mean_collision_speed", "collisions_per_km", "damage_per_km", "distance_per_episode", "off_road_rate", "mean_speed",
            "mean_collision_speed_iqm_ci_low", "mean_collision_speed_vs_baseline", "mean_collision_speed_vs_constant"} <= set(h.columns)
    ledger = pd.read_csv(paths("smoke").figures / "claims.csv")
    assert len(ledger) >= 10 and ledger["verdict"].notna().all()


def test_results_rebuild_from_the_committed_records_alone(tmp_path):
    """`make figures` on a fresh clone: no data, no networks, no runs; only the records."""
    import json
    import os
    import shutil
    import subprocess
    import sys

    import pandas as pd

    built = paths("smoke")
    shutil.copytree(built.root / "results", tmp_path / "smoke" / "results")
    env = {**os.environ, "UARL_BUILD": str(tmp_path)}
    subprocess.run([sys.executable, "-m", "uarl.notebook", "07_results", "--profile", "smoke"], check=True, env=env,
                   capture_output=True)
    figures = tmp_path / "smoke" / "figures"
    assert json.loads((figures / "manifest.json").read_text())["read_from"] == "records"
    for table in ("headline.csv", "study_comparisons.csv", "study_per_seed.csv", "study_frontier.csv"):
        pd.testing.assert_frame_equal(pd.read_csv(figures / table), pd.read_csv(built.figures / table))
    # a record that does not match (corrupted) is refused, naming the run
    from uarl.stages import Stages

    name = next(r.artifact.dir.name for r in Stages("smoke").runs if r.condition.name == "constant" and r.seed == 1)
    victim = tmp_path / "smoke" / "results" / "runs" / name  # this study's record (older ones may lie beside it)
    (victim / "episodes.csv").write_text("corrupt")
    r = subprocess.run([sys.executable, "-m", "uarl.notebook", "07_results", "--profile", "smoke"], env=env,
                       capture_output=True, text=True)
    assert r.returncode != 0 and "constant_seed1" in (r.stdout + r.stderr)


def test_the_report_is_a_page_per_executed_notebook_showing_its_figures():
    from uarl import report

    index = report.build("smoke")
    text = index.read_text()
    for name in notebook_names():
        page = index.parent / f"{name}.html"
        assert f'href="{name}.html"' in text and page.exists()
    for name in ("01_data", "03_mc_dropout", "07_results", "08_competence"):  # notebooks that draw figures: embedded, self-contained
        page = (index.parent / f"{name}.html").read_text()
        assert page.count('src="data:image/png;base64,') >= 1, name
