"""The controlled study's analysis (``uarl.analysis.metrics``, ``effects``, ``dose``, ``ledger``, ``answer``) on logs whose
answers are known."""

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from uarl import config
from uarl.analysis import answer, conditions, dose, effects, ledger, metrics


def _episode(cond, seed, episode, start_step, speeds, end, env=0):
    """Steps of one episode: constant 0.2 s steps, distance the integral of speed."""
    speeds = np.asarray(speeds, float)
    n = len(speeds)
    dist = np.cumsum(speeds * 0.2)
    term = [""] * (n - 1) + [end]
    c_coll = np.zeros(n)
    if end == "collision":
        c_coll[-1] = speeds[-1] ** 2
    return pd.DataFrame({"condition": cond, "seed": seed, "step": start_step + np.arange(n), "episode": episode, "env": env,
                         "t": np.arange(n), "speed": speeds, "throttle": 0.0, "steering": 0.0, "g": 0.1, "signal": 0.01,
                         "r_task": 0.0, "c_coll": c_coll, "c_risk": 0.0, "reward": 0.0, "gap": np.inf, "ttc": np.inf,
                         "lateral_offset": 0.0, "distance": dist, "crashed": [False] * (n - 1) + [end == "collision"],
                         "off_road": [False] * (n - 1) + [end == "off_road"], "termination": term})


def _steps():
    parts = []
    for seed in (0, 1):
        # fast: 2 collisions at 10 m/s (+ seed), one off-road; slow: 1 collision at 4 m/s, one time-out
        parts += [_episode("fast", seed, 0, 1, [10] * 50, "collision"), _episode("fast", seed, 1, 51, [10] * 50, "off_road"),
                  _episode("fast", seed, 2, 101, [10] * 49 + [10 + seed], "collision")]
        parts += [_episode("slow", seed, 0, 1, [4] * 100, "collision"), _episode("slow", seed, 1, 101, [4] * 50, "time")]
    return pd.concat(parts, ignore_index=True)


def test_per_seed_metrics_are_the_logged_quantities():
    steps = _steps()
    m = metrics.per_seed_metrics(steps, learning_starts=100).set_index(["condition", "seed", "window"])
    fast0 = m.loc[("fast", 0, "all")]
    assert fast0["collisions"] == 2 and fast0["mean_collision_speed"] == pytest.approx(10)
    assert fast0["km"] == pytest.approx(150 * 10 * 0.2 / 1000)
    assert fast0["collisions_per_km"] == pytest.approx(2 / 0.3)
    assert fast0["damage_per_km"] == pytest.approx(200 / 0.3)
    assert fast0["off_road_rate"] == pytest.approx(1 / 3) and fast0["distance_per_episode"] == pytest.approx(100)
    assert m.loc[("fast", 1, "all")]["mean_collision_speed"] == pytest.approx(10.5)
    slow = m.loc[("slow", 0, "all")]
    assert slow["mean_collision_speed"] == pytest.approx(4) and slow["mean_speed"] == pytest.approx(4)
    # after the warm-up (steps > 100): fast keeps only its third episode, slow only its time-out
    assert m.loc[("fast", 0, "after_warmup")]["collisions"] == 1 and m.loc[("slow", 0, "after_warmup")]["collisions"] == 0
    # common distance: slow drives 0.12 km in all; fast is cut there (its first 60 steps: one collision)
    cd = m.xs("common_distance", level="window")
    assert cd["km"].max() == pytest.approx(0.12, abs=1e-6)
    assert cd.loc[("fast", 0), "collisions"] == 1


def test_paired_comparison_is_exact_and_paired():
    rng = np.random.default_rng(0)
    control = pd.Series(rng.normal(5, 1, 10))
    treat = control - 0.5 - rng.uniform(0, 0.1, 10)  # every seed lower: the smallest two-sided p of 10 pairs
    r = effects.paired_comparison(treat, control, lower_is_better=True, n_boot=2000)
    assert r["pairs"] == 10 and r["p_permutation"] == pytest.approx(2 / 2**10)
    assert r["difference_ci_high"] < 0 and r["relative_ci_high"] < 0
    assert r["prob_improvement"] > 0.5
    # unpaired noise much larger than the paired effect: the paired interval still excludes 0
    base = pd.Series(rng.normal(0, 10, 10))
    r2 = effects.paired_comparison(base - 1, base, True, n_boot=2000)
    assert r2["difference"] == pytest.approx(-1) and r2["difference_ci_high"] < 0
    # no effect: p = 1, interval around 0
    r3 = effects.paired_comparison(base, base, True, n_boot=500)
    assert r3["p_permutation"] == 1.0 and r3["difference"] == 0
    # seeds missing in one condition are dropped from the pairs
    r4 = effects.paired_comparison(pd.Series([1.0, np.nan, 3.0]), pd.Series([2.0, 2.0, np.nan]), True, n_boot=100)
    assert r4["pairs"] == 1 and np.isnan(r4["p_permutation"])


def test_iqm_and_probability_of_improvement():
    assert effects.iqm([1, 2, 3, 4, 100, 200, 5, 6]) == pytest.approx(np.mean([3, 4, 5, 6]))
    assert effects.probability_of_improvement([1, 2], [3, 4]) == 1.0
    assert effects.probability_of_improvement([3, 4], [1, 2]) == 0.0
    assert effects.probability_of_improvement([1, 2], [1, 2]) == 0.5
    lo, hi = effects.bootstrap_ci(np.arange(20.0), np.mean, n_boot=2000)
    assert lo < 9.5 < hi


def test_bootstrap_ci_is_the_row_by_row_percentile_bootstrap_to_the_last_bit():
    """The vectorised resampling gives exactly the floats of drawing and scoring one resample at a time
    (the committed tables were written by that loop and must stay byte-identical)."""
    import scipy.stats as sps

    def reference(x, statistic, n_boot, seed, level=0.95):
        rng = np.random.default_rng(seed)
        reps = np.array([statistic(x[rng.integers(len(x), size=len(x))]) for _ in range(n_boot)])
        return tuple(float(v) for v in np.quantile(reps[np.isfinite(reps)], [(1 - level) / 2, (1 + level) / 2]))

    for trial in range(10):
        r = np.random.default_rng(trial)
        x = r.lognormal(size=int(r.integers(2, 41))) * r.choice([1e-3, 1.0, 1e4])
        for statistic in (effects.iqm, np.mean, np.median, lambda v: float(sps.gmean(v))):
            assert effects.bootstrap_ci(x, statistic, 200, trial) == reference(x, statistic, 200, trial)
    assert all(np.isnan(effects.bootstrap_ci([np.nan, 1.0])))  # one finite value: no interval


def test_flatness_measures_the_fitted_change_over_the_last_window():
    flat = pd.DataFrame({"condition": "b", "seed": 0, "end_step": np.arange(100, 1001, 10), "distance": 50.0})
    rising = flat.assign(seed=1, distance=flat["end_step"] / 10.0)
    f = metrics.flatness(pd.concat([flat, rising]), 1000, 0.2).set_index("seed")
    assert f.loc[0, "relative_change"] == pytest.approx(0)
    # distance = step/10: over the last 200 steps (episodes ending at 810..1000) it rises by 20 around a mean of 90.5
    assert f.loc[1, "relative_change"] == pytest.approx(20 / 90.5, rel=1e-6)


def test_speed_bins_count_distance_and_collisions_where_they_happen():
    steps = _steps()
    r = metrics.speed_bin_rates(steps, [0, 5, 12]).set_index(["condition", "seed", "bin"])
    assert r.loc[("fast", 0, "[5.0, 12.0)"), "collisions"] == 2 and r.loc[("fast", 0, "[0.0, 5.0)"), "km"] == 0
    assert r.loc[("slow", 0, "[0.0, 5.0)"), "collisions_per_km"] == pytest.approx(1 / 0.12)


def _conditions():
    s = config.validate({"conditions": [
        {"name": "baseline"}, {"name": "aware", "l_risk": 0.02, "risk": {"estimator": "mc_dropout"}},
        {"name": "constant", "l_risk": 0.02, "risk": {"estimator": "constant"}},
        {"name": "constant_high", "l_risk": 0.04, "risk": {"estimator": "constant"}},
        {"name": "aware_high", "l_risk": 0.04, "risk": {"estimator": "mc_dropout"}}]})
    return s.conditions


def test_controls_are_matched_by_l_risk_and_the_dose_response_is_ordered():
    cs = _conditions()
    assert conditions.matched_constant(cs, "aware") == "constant" and conditions.matched_constant(cs, "aware_high") == "constant_high"
    assert conditions.matched_constant(cs, "baseline") is None
    assert conditions.dose_response(cs) == ["baseline", "constant", "constant_high"]


def test_headline_has_a_row_per_condition_with_comparisons_to_baseline_and_constant():
    rng = np.random.default_rng(1)
    rows = []
    for c, mu in (("baseline", 10), ("aware", 7), ("constant", 8), ("constant_high", 6), ("aware_high", 5)):
        for seed in range(10):
            rows.append({"condition": c, "seed": seed, "window": "all", **{m: mu + rng.normal(0, 0.2) for m in metrics.METRICS}})
    per_seed = pd.DataFrame(rows)
    summary = effects.summary(per_seed, "all", n_boot=500)
    pairs = [("aware", "baseline"), ("aware", "constant"), ("constant", "baseline"), ("constant_high", "baseline"),
             ("aware_high", "baseline"), ("aware_high", "constant_high")]
    comp = effects.comparisons(per_seed, pairs, "all", n_boot=500)
    h = effects.headline(summary, comp, _conditions(), "baseline")
    assert list(h.index) == ["baseline", "aware", "constant", "constant_high", "aware_high"]
    assert (h["seeds"] == 10).all()
    assert h.loc["aware", "mean_collision_speed_vs_baseline"] == pytest.approx(7 / 10 - 1, abs=0.03)
    assert h.loc["aware", "mean_collision_speed_vs_constant"] == pytest.approx(7 / 8 - 1, abs=0.03)
    assert h.loc["aware_high", "mean_collision_speed_vs_constant"] == pytest.approx(5 / 6 - 1, abs=0.03)
    assert np.isnan(h.loc["baseline"].get("mean_collision_speed_vs_baseline", np.nan))
    lines = effects.primary_lines(comp, "aware", ["constant", "baseline"])
    assert len(lines) == 2 and all("EXCLUDES" in line for line in lines)
    rows = ledger.headline_claims(comp, "aware", "constant", "x")
    assert [r["verdict"] for r in rows] == ["reproduced", "reproduced"]


def test_claim_verdicts_follow_the_interval():
    assert ledger._direction_verdict(-0.1, -0.2, -0.05) == "reproduced"
    assert ledger._direction_verdict(0.1, 0.05, 0.2) == "contradicted"
    assert ledger._direction_verdict(0.0, -0.1, 0.1).startswith("not reproduced")
    assert ledger._direction_verdict(0.0, np.nan, np.nan).startswith("not reproduced")


def test_the_variance_rise_claim_reads_the_step_logs():
    parts = []
    for seed in range(4):
        e = _episode("aware", seed, 0, 1, [5] * 40, "collision")
        e["signal"] = np.linspace(0.001, 0.01 + 0.001 * seed, 40)  # rises towards the collision
        parts.append(e)
    row = ledger.variance_rise_claim(pd.concat(parts, ignore_index=True), "aware", "x", n_boot=500)
    assert row["verdict"] == "reproduced" and "4 collision episodes" in row["ours"]
    falling = pd.concat([p.assign(signal=p["signal"].to_numpy()[::-1]) for p in parts], ignore_index=True)
    assert ledger.variance_rise_claim(falling, "aware", "x", n_boot=500)["verdict"] == "contradicted"


def test_episode_animation_writes_a_gif_with_every_frame(tmp_path):
    from PIL import Image

    from uarl.analysis import animation

    n = 6
    rng = np.random.default_rng(0)
    rec = {"images": (rng.random((n, 3, 16, 16)) * 255).astype(np.uint8), "speed": np.linspace(0, 5, n),
           "g": np.linspace(0, 0.2, n), "termination": "collision"}
    path = animation.episode_animation(rec, tmp_path / "a" / "ep.gif", "test", fps=4)
    with Image.open(path) as im:
        assert im.format == "GIF" and im.n_frames == n
    assert not list((tmp_path / "a").glob(".*"))  # no temporary file left behind


def test_the_animation_is_matplotlibs_pillow_gif_byte_for_byte(tmp_path):
    """The one-draw-per-frame writer gives the bytes of FuncAnimation.save with PillowWriter."""
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter

    from uarl.analysis import animation

    def figure():
        fig, ax = plt.subplots(figsize=(3, 2))
        ax.plot(np.arange(7), np.arange(7) ** 2)
        line = ax.axvline(0, color="k")
        ax.set_title("cursor", fontsize=8)

        def update(i):
            line.set_xdata([i, i])
            return [line]
        return fig, update

    fig, update = figure()
    FuncAnimation(fig, update, frames=7, blit=False).save(tmp_path / "mpl.gif", writer=PillowWriter(fps=5))
    plt.close(fig)
    fig, update = figure()
    animation._save_gif(fig, update, 7, tmp_path / "ours.gif", 5)
    plt.close(fig)
    assert (tmp_path / "ours.gif").read_bytes() == (tmp_path / "mpl.gif").read_bytes()


def _tradeoff_metrics(points, seeds=8, noise=0.5, seed=3):
    """Per-seed rows: each condition at its (mean_speed, damage_per_km) plus noise."""
    rng = np.random.default_rng(seed)
    rows = []
    for c, (x, y) in points.items():
        for s in range(seeds):
            rows.append({"condition": c, "seed": s, "window": "all", **{m: 1.0 + rng.normal(0, 0.01) for m in metrics.METRICS},
                         "mean_speed": x + rng.normal(0, 0.05),
                         "damage_per_km": y + rng.normal(0, noise), "distance_per_episode": 50 + x,
                         "mean_collision_speed": x})
    return pd.DataFrame(rows)


def test_frontier_residual_is_the_distance_below_the_speed_penalty_curve():
    dose_runs = {"baseline": (6, 100), "constant_low": (5, 60), "constant": (4, 40), "constant_high": (3, 30)}
    per_seed = _tradeoff_metrics({**dose_runs, "below": (4.5, 30), "on": (3.5, 35), "fast": (7, 10)})
    both = dose.frontier(per_seed, ["below", "on", "fast"], list(dose_runs), axes=[("mean_speed", "damage_per_km")], n_boot=500)
    assert sorted(set(both["curve"])) == ["linear", "log"] and len(both) == 6
    # the log curve at 4.5 m/s is the geometric mean of 40 and 60
    assert both[(both["treatment"] == "below") & (both["curve"] == "log")]["y_curve"].iloc[0] == pytest.approx(49.0, abs=1.5)
    f = both[both["curve"] == "linear"].set_index("treatment")
    # the curve at 4.5 m/s is halfway between 40 and 60: 50, so the residual is 30 - 50
    assert f.loc["below", "y_curve"] == pytest.approx(50, abs=1.5)
    assert f.loc["below", "residual"] == pytest.approx(-20, abs=1.5)
    assert f.loc["below", "relative_residual"] == pytest.approx(-0.4, abs=0.03)
    assert f.loc["below", "residual_ci_high"] < 0 and f.loc["below", "p_below"] == 1.0
    assert abs(f.loc["on", "residual"]) < 1.5 and f.loc["on", "residual_ci_high"] - f.loc["on", "residual_ci_low"] < 3
    assert np.isnan(f.loc["fast", "residual"]) and f.loc["fast", "inside"] == 0.0   # faster than the baseline: no extrapolation
    assert (f["seeds"] == 8).all()
    comp = effects.comparisons(per_seed, [("below", "constant"), ("below", "baseline")], "all", n_boot=200)
    text = answer.exploratory_lines(comp, dose.frontier(per_seed, ["below"], list(dose_runs), n_boot=200), "below", ["constant", "baseline"])
    assert "BELOW the speed penalty's curve" in text and "vs constant" in text and "log interpolation" in text
    assert text.startswith("INTERIM, 8 paired seeds")
    assert not answer.exploratory_lines(comp, dose.frontier(per_seed, ["below"], list(dose_runs), n_boot=50), "below", ["constant"],
                         required_seeds=8).startswith("INTERIM")
    front = dose.frontier(per_seed, ["below", "on", "fast"], list(dose_runs), n_boot=200)
    assert ledger.frontier_claim(front, "below", "x")["verdict"] == "reproduced"
    assert ledger.frontier_claim(front, "fast", "x")["verdict"].startswith("not reproduced")
    placebo = dose.frontier(_tradeoff_metrics({**dose_runs, "below": (4.5, 30), "placebo": (4.5, 31)}), ["below", "placebo"],
                          list(dose_runs), n_boot=200)
    assert ledger.frontier_claim(placebo, "below", "x", "placebo")["verdict"] == "not reproduced (the placebo placebo sits below the curve too)"
    above = dose.frontier(_tradeoff_metrics({**dose_runs, "below": (4.5, 30), "placebo": (4.5, 70)}), ["below", "placebo"],
                        list(dose_runs), n_boot=200)
    assert ledger.frontier_claim(above, "below", "x", "placebo")["verdict"] == "reproduced"   # a placebo not below


def test_frontier_uses_only_seeds_every_condition_has():
    dose_runs = {"baseline": (6, 100), "constant": (4, 40)}
    per_seed = _tradeoff_metrics({**dose_runs, "t": (5, 70)}, seeds=5)
    per_seed = per_seed[~((per_seed["condition"] == "constant") & (per_seed["seed"] == 4))]
    f = dose.frontier(per_seed, ["t"], list(dose_runs), axes=[("mean_speed", "damage_per_km")], n_boot=200, curves=("linear",))
    assert len(f) == 1 and f.loc[0, "seeds"] == 4
    one = per_seed[per_seed["seed"] == 0]
    assert np.isnan(dose.frontier(one, ["t"], list(dose_runs), n_boot=50)["residual"]).all()


def test_cost_sums_the_runs_manifests_per_condition():
    def man(cond, seconds, ms, resumed=None, machine=True):
        m = {"name": f"{cond}_seed0", "params": {"condition": {"name": cond}}, "seconds": seconds, "steps": 100,
             "cpu_ms_per_transition": ms, "resumed_from": resumed, "git_commit": "abcdef123"}
        return {**m, "machine": {"cpu": "CPU", "cores": 2, "arch": "x86_64"}} if machine else m
    c = metrics.cost([man("a", 3600, 10), man("a", 1800, 20, resumed=50), man("b", 360, 30, machine=False)])
    assert c.loc["a", "runs"] == 2 and c.loc["a", "wall_hours"] == pytest.approx(1.5) and c.loc["a", "resumed"] == 1
    assert c.loc["a", "cpu_ms_per_transition"] == pytest.approx(15) and c.loc["b", "machines"] == "not recorded"
    assert c.loc["all", "runs"] == 3 and c.loc["all", "transitions"] == 300 and c.loc["all", "wall_hours"] == pytest.approx(1.6)
    assert c.loc["a", "machines"] == "CPU x2" and c.loc["all", "machines"] == "CPU x2 (2 runs); not recorded (1 run)"


def test_interim_verdicts_say_so_until_the_seeds_are_in():
    rows = [{"claim": "a", "verdict": "reproduced", "source": "figures/table1_mc_dropout.csv"},
            {"claim": "b", "verdict": "reproduced", "source": "figures/study_comparisons.csv"},
            {"claim": "c", "verdict": "contradicted", "source": "collisions.csv of the runs"}]
    marked = ledger.mark_interim(rows, 3, 10)
    assert [r["verdict"] for r in marked] == ["reproduced", "interim (3 of 10 seeds): reproduced",
                                              "interim (3 of 10 seeds): contradicted"]
    assert ledger.mark_interim(rows, 10, 10) == rows


def test_detectable_change_is_the_paired_t_tests_80_percent_power_effect():
    # simulate paired seeds whose true relative change equals the predicted minimum detectable
    # effect: a paired t-test at 5% should reject in about 80% of the studies
    sd, mu, n = 0.5, 5.0, 10
    mde = effects.detectable_change(sd, mu, n)
    assert 0.05 < mde < 0.2 and effects.detectable_change(sd, mu, 40) < mde / 1.9  # ~1/sqrt(n)
    rng = np.random.default_rng(0)
    d = rng.normal(-mde * mu, sd, size=(4000, n))
    p = sps.ttest_1samp(d, 0.0, axis=1).pvalue
    assert (p < 0.05).mean() == pytest.approx(0.8, abs=0.03)
    assert np.isnan(effects.detectable_change(sd, mu, 1)) and np.isnan(effects.detectable_change(np.nan, mu, 5))
    assert effects.seeds_needed(sd, mu, mde) == n  # the inverse
    assert effects.detectable_change(sd, mu, effects.seeds_needed(sd, mu, 0.03)) <= 0.03 < effects.detectable_change(
        sd, mu, effects.seeds_needed(sd, mu, 0.03) - 1)
    assert effects.seeds_needed(np.nan, mu, 0.1) is None


def test_interim_answer_states_what_ten_seeds_could_resolve():
    rng = np.random.default_rng(1)
    rows = [{"condition": c, "seed": s, "window": "all", **{m: mu + rng.normal(0, 0.3) for m in metrics.METRICS}}
            for c, mu in (("aware", 4.8), ("constant", 5.0)) for s in range(4)]
    comp = effects.comparisons(pd.DataFrame(rows), [("aware", "constant")], "all", n_boot=200)
    r = comp[comp["metric"] == "mean_collision_speed"].iloc[0]
    lines = effects.primary_lines(comp, "aware", ["constant"], required_seeds=10)
    assert len(lines) == 2 and f"±{effects.detectable_change(r['sd_difference'], r['mean_control'], 10):.1%}" in lines[1]
    assert "-7.64%" in lines[1] and f"about {effects.seeds_needed(r['sd_difference'], r['mean_control'], -0.0764)} seeds" in lines[1]
    done = effects.primary_lines(comp, "aware", ["constant"], required_seeds=4)  # all seeds in: the resolution at these seeds
    assert "at these 4 paired seeds" in done[1] and f"±{effects.detectable_change(r['sd_difference'], r['mean_control'], 4):.1%}" in done[1]
    assert len(effects.primary_lines(comp, "aware", ["constant"])) == 1


def test_answer_says_so_when_there_is_no_collision_damage_to_compare():
    rows = [{"condition": c, "seed": s, "window": "all", **{m: 1.0 for m in metrics.METRICS}, "mean_speed": x,
             "damage_per_km": 0.0} for c, x in (("baseline", 6), ("constant", 4), ("aware", 5)) for s in range(3)]
    df = pd.DataFrame(rows)
    text = answer.exploratory_lines(effects.comparisons(df, [("aware", "constant")], "all", n_boot=50),
                     dose.frontier(df, ["aware"], ["baseline", "constant"], n_boot=50), "aware", ["constant"])
    assert "no collision damage to compare" in text and "nan" not in text.lower()


def test_a_null_headline_says_whether_it_excludes_the_papers_effect():
    def verdict(lo, hi):
        comp = pd.DataFrame([{"treatment": "aware", "control": "constant", "window": "all", "metric": "mean_collision_speed",
                              "pairs": 10, "mean_control": 5.0, "mean_treatment": 5.0 * (1 + (lo + hi) / 2),
                              "relative_change": (lo + hi) / 2, "relative_ci_low": lo, "relative_ci_high": hi,
                              "p_permutation": 0.5}])
        return ledger.headline_claims(comp, "aware", "constant", "x")[0]["verdict"]

    assert verdict(-0.15, 0.08).startswith("not reproduced (inconclusive")
    assert verdict(-0.05, 0.03) == "not reproduced (the interval includes no change and excludes the paper's -7.64%)"
    assert verdict(-0.15, -0.02) == "reproduced" and verdict(0.02, 0.1) == "contradicted"


def test_vectorised_curve_residuals_are_the_per_replicate_ones_to_the_last_bit():
    """Knots hit exactly, tied knots, points outside the curve and a dose with no damage (log curve: NaN)."""
    rng = np.random.default_rng(1)
    for trial in range(60):
        k, B = int(rng.integers(2, 7)), 40
        dx, dy = np.round(rng.uniform(0, 5, (k, B)), 1), rng.uniform(0.1, 3, (k, B))
        if trial % 3 == 0:
            dy[0] = 0.0
        xt = np.where(rng.random(B) < 0.3, dx[rng.integers(k), np.arange(B)], rng.uniform(-0.5, 5.5, B))
        yt = rng.uniform(0, 3, B)
        for curve in dose.CURVES:
            ref = np.array([dose._curve_residual(xt[i:i + 1], yt[i:i + 1], dx[:, i:i + 1], dy[:, i:i + 1], curve) for i in range(B)])
            assert np.array_equal(dose._curve_residuals(xt, yt, dx, dy, curve), ref, equal_nan=True)


def test_probability_of_improvement_of_bootstrap_rows_is_the_per_row_one():
    rng = np.random.default_rng(2)
    t, c = np.round(rng.normal(size=12), 1), np.round(rng.normal(size=12), 1)  # ties included
    idx = rng.integers(12, size=(300, 12))
    for lower in (True, False):
        ref = np.array([effects.probability_of_improvement(t[i], c[i], lower) for i in idx])
        assert np.array_equal(effects._poi_rows(t[idx], c[idx], lower), ref)
