"""Smoke execution of every notebook, in order, at tiny scale (params/smoke.yaml)."""

import pytest

from uarl.notebook import notebook_names, run
from uarl.paths import paths

EXPECTED = {
    "01_data": ["fig2_steering_distribution.png", "fig2_steering_distribution.pdf", "camera_frames.png"],
    "02_imitation": ["il_training_curves.png", "il_predicted_vs_true.png"],
    "03_mc_dropout": ["table1_mc_dropout.csv", "table1_mc_dropout.md", "fig3_uncertainty_demo.png", "fig3_uncertainty_demo.pdf"],
    "04_ddpg": [],
    "05_results": ["fig4_collision_speed.png", "fig4_collision_speed.pdf", "headline.csv", "headline.md",
                   "fig5_variance_episode.png", "fig6_variance_states.png", "learning_curves.png"],
}


@pytest.mark.parametrize("name", notebook_names())
def test_notebook_runs_at_smoke_scale(name):
    out = run(name, "smoke", log_output=False)
    assert out.exists()
    figures = paths("smoke").figures
    for f in EXPECTED[name]:
        assert (figures / f).stat().st_size > 300, f


def test_unknown_profile_fails_fast():
    with pytest.raises(FileNotFoundError, match="profile='nope'"):
        run("01_data", "nope")


def test_table1_has_the_three_paper_configs():
    import pandas as pd

    t = pd.read_csv(paths("smoke").figures / "table1_mc_dropout.csv")
    assert list(zip(t["p_dropout"], t["N"])) == [(0.2, 10), (0.3, 20), (0.4, 20)]
    assert {"NLL_paper_formula", "NLL_gaussian", "MSE", "L1", "paper_NLL", "paper_MSE", "paper_L1"} <= set(t.columns)
    assert t["mean_variance"].is_monotonic_increasing  # more dropout, more variance


def test_headline_has_both_conditions():
    import pandas as pd

    h = pd.read_csv(paths("smoke").figures / "headline.csv", index_col=0)
    assert set(h.index) == {"baseline", "uncertainty_aware"}
    assert {"collisions", "mean_collision_speed", "collisions_per_km", "ci95_low", "ci95_high"} <= set(h.columns)
