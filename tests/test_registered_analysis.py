"""The registered protocol's analyses (``uarl.analysis.effects`` primary/secondary, ``dose``, ``deployment``, ``mechanism``,
``ledger``, ``answer``) on data whose answer is known by construction."""

from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from uarl import config
from uarl.analysis import answer, deployment, dose, effects, ledger, mechanism

PRE = config.PreregConfig()


def _pairs(effect: float, n: int = 20, noise: float = 0.05, seed: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    rows = []
    for s in range(n):
        base = rng.lognormal(0.7, 0.2)
        rows.append({"condition": "control", "seed": s, "window": "all", "mean_collision_speed": base})
        rows.append({"condition": "treat", "seed": s, "window": "all",
                     "mean_collision_speed": base * (1 + effect) * rng.lognormal(0, noise)})
    return pd.DataFrame(rows)


def test_primary_detects_a_built_in_effect_and_shows_equivalence_of_none():
    p = effects.primary(_pairs(-0.15), "treat", "control", PRE, n_boot=500)
    assert p["pairs"] == 20 and p["superiority"] == "lower"
    assert -0.2 < p["change"] < -0.1 and p["conservative"][1] < 0 and not p["tost"]["equivalent"]
    assert p["excludes_paper_effect"]  # -15% is resolved from -7.64% at this spread
    assert p["paired_correlation"] > 0.9 and p["seeds_needed_unpaired"] > p["seeds_needed_paired"]
    q = effects.primary(_pairs(0.0, noise=0.02), "treat", "control", PRE, n_boot=500)
    assert q["superiority"] == "none" and q["tost"]["equivalent"]
    text = "\n".join(effects.primary_text(q, PRE))
    assert "EQUIVALENT" in text and "no difference shown" in text


def test_primary_refuses_fewer_than_three_pairs():
    p = effects.primary(_pairs(-0.1, n=2), "treat", "control", PRE)
    assert "at least 3" in p["error"] and "at least 3" in effects.primary_text(p, PRE)[0]


def test_detectable_change_shrinks_with_seeds_and_matches_the_power():
    d10, d40 = effects.detectable(10, 0.2), effects.detectable(40, 0.2)
    assert d40 < d10 < 1
    from uarl.analysis import stats
    assert stats.power_paired_t(40, -np.log1p(-d40), 0.2) == pytest.approx(0.8, abs=0.01)


def test_secondary_family_is_holm_adjusted():
    a, b = _pairs(-0.3, seed=1), _pairs(-0.01, seed=2)
    b["condition"] = b["condition"].map({"control": "c2", "treat": "t2"})
    out = effects.secondary(pd.concat([a, b]), [("treat", "control"), ("t2", "c2")], n_boot=200)
    assert list(out["pair"]) == ["treat vs control", "t2 vs c2"]
    assert (out["p_holm"] >= out["p_t"]).all() and out.iloc[0]["reject_holm"]
    assert out.iloc[0]["p_holm"] == pytest.approx(min(1, 2 * out.iloc[0]["p_t"]))


def _dose_data(factor: dict, seed: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    rows = []
    for c, v in {"baseline": 9.0, "c1": 8.0, "c2": 7.0, "c3": 6.0}.items():
        for s in range(10):
            x = v * rng.lognormal(0, 0.05)
            rows.append({"condition": c, "seed": s, "window": "all", "mean_speed": x, "damage_per_km": 2 * x ** 2 * rng.lognormal(0, 0.1)})
    for c, f in factor.items():
        for s in range(10):
            x = 7.5 * rng.lognormal(0, 0.05)
            rows.append({"condition": c, "seed": s, "window": "all", "mean_speed": x,
                         "damage_per_km": f * 2 * x ** 2 * rng.lognormal(0, 0.1)})
    return pd.DataFrame(rows)


def test_dose_model_recovers_the_power_law_and_puts_an_informative_signal_below_it():
    m = dose.dose_model(_dose_data({"oracle": 0.7, "placebo": 1.0}), ["oracle", "placebo"], ["baseline", "c1", "c2", "c3"],
                      n_boot=300).set_index("treatment")
    assert m.loc["oracle", "b"] == pytest.approx(2.0, abs=0.3) and m.loc["oracle", "dose_runs"] == 40
    assert m.loc["oracle", "below"] and -0.4 < m.loc["oracle", "relative_residual"] < -0.2
    assert not m.loc["placebo", "below"] and m.loc["placebo", "conservative_low"] < 0 < m.loc["placebo", "conservative_high"]
    for t in ("oracle", "placebo"):  # the conservative interval contains both of its parts
        r = m.loc[t]
        assert r["conservative_low"] <= min(r["t_low"], r["bca_low"]) + 1e-12
        assert r["conservative_high"] >= max(r["t_high"], r["bca_high"]) - 1e-12
        assert r["inside"]
    mid, lo, hi = dose.model_curve(m.loc["oracle"], np.array([6.0, 8.0]))
    assert (lo < mid).all() and (mid < hi).all() and mid[1] / mid[0] == pytest.approx((8 / 6) ** m.loc["oracle", "b"])


def _bent_dose_data(seed: int = 0) -> pd.DataFrame:
    """Dose runs whose log damage is a parabola in log speed (a power law misfits them)."""
    rng = np.random.default_rng(seed)
    rows = []
    for c, v in {"baseline": 12.0, "c1": 8.0, "c2": 5.0, "c3": 3.0, "c4": 2.0}.items():
        for s in range(10):
            x = v * rng.lognormal(0, 0.05)
            ly = np.log(2.0) + 2 * np.log(x) + 1.5 * (np.log(x) - np.log(5.0)) ** 2
            rows.append({"condition": c, "seed": s, "window": "all", "mean_speed": x, "damage_per_km": np.exp(ly) * rng.lognormal(0, 0.1)})
    return pd.DataFrame(rows)


def test_dose_fit_check_flags_a_power_law_that_misfits_its_own_dose_runs():
    straight = dose.dose_fit_check(_dose_data({}), ["baseline", "c1", "c2", "c3"]).set_index("condition")
    assert list(straight.index) == ["baseline", "c1", "c2", "c3"] and (straight["seeds"] == 10).all()
    assert straight["relative_residual"].abs().max() < 0.06  # the power law holds: every dose run near 0
    bent = dose.dose_fit_check(_bent_dose_data(), ["baseline", "c1", "c2", "c3", "c4"]).set_index("condition")
    assert bent.loc["c2", "misfit"] and bent.loc["c2", "t_high"] < 0  # the middle dose lies below the fitted line
    assert bent.loc["baseline", "misfit"] and bent.loc["baseline", "t_low"] > 0  # the ends above it
    lines = dose.fit_check_lines(bent.reset_index(), [])
    assert "post hoc" in lines[0] and "MISFITS" in lines[0]
    assert "no misfit shown" in dose.fit_check_lines(straight.assign(misfit=False).reset_index(), [])[0]


def test_speed_adjusted_moves_the_constant_along_the_slope_only():
    d = _bent_dose_data()
    c2 = d[d["condition"] == "c2"]
    same = c2.assign(condition="t", mean_speed=c2["mean_speed"] * 1.1, damage_per_km=c2["damage_per_km"] * 1.1 ** 2.0)
    lower = same.assign(condition="u", damage_per_km=same["damage_per_km"] * 0.8)
    d = pd.concat([d, same, lower], ignore_index=True)
    a = dose.speed_adjusted(d, "t", "c2", b=2.0)
    assert a["pairs"] == 10 and a["change"] == pytest.approx(0.0, abs=1e-9) and a["speed_ratio"] == pytest.approx(0.1)
    u = dose.speed_adjusted(d, "u", "c2", b=2.0)
    assert u["change"] == pytest.approx(-0.2) and u["t_high"] < 0
    # the fitted-model residual of the same treatment reads the curve's bend at c2 instead
    m = dose.dose_model(d, ["t"], ["baseline", "c1", "c2", "c3", "c4"], n_boot=100).set_index("treatment")
    assert m.loc["t", "relative_residual"] < -0.1
    text = dose.fit_check_lines(dose.dose_fit_check(d, ["baseline", "c1", "c2", "c3", "c4"]), [u])[1]
    assert "u vs c2 -20.0%" in text and "10 paired seeds" in text


def test_positive_control_verdict_follows_the_model():
    data = _dose_data({"oracle": 0.7})
    model = dose.dose_model(data, ["oracle"], ["baseline", "c1", "c2", "c3"], n_boot=200)
    conds = [SimpleNamespace(name="oracle", kind="positive_control"), SimpleNamespace(name="c2", kind="dose")]
    pc, lines = dose.positive_control(data, conds, model, pd.DataFrame(columns=["treatment", "x", "y", "window", "curve"]),
                                    {"oracle": "c2"}, PRE, n_boot=200)
    assert pc.iloc[0]["detected"] and "DETECTS" in lines[0] and "oracle vs c2" in lines[1]
    model2 = dose.dose_model(_dose_data({"oracle": 1.0}), ["oracle"], ["baseline", "c1", "c2", "c3"], n_boot=200)
    pc2, lines2 = dose.positive_control(data, conds, model2, pd.DataFrame(columns=["treatment", "x", "y", "window", "curve"]),
                                      {}, PRE, n_boot=200)
    assert not pc2.iloc[0]["detected"] and "NOT detected" in lines2[0]


def test_deployment_per_run_and_the_competence_gate():
    rows = []
    for seed, limits in ((0, [1, 1, 1, 1]), (1, [1, 0, 0, 0])):
        for mp in ("track", "oval", "large"):
            for e, lim in enumerate(limits):
                crash = not lim
                rows.append({"condition": "a", "seed": seed, "map": mp, "episode": e, "limit": bool(lim), "off_road": False,
                             "collision": crash, "impact_speed": 3.0 if crash else np.nan, "distance": 300.0 if lim else 100.0,
                             "mean_speed": 8.0})
    per, summ = deployment.deployment(pd.DataFrame(rows), ["track", "oval"], 0.8)
    r1 = per[(per["seed"] == 1) & (per["map"] == "track")].iloc[0]
    assert r1["limit_rate"] == 0.25 and r1["collisions_per_km"] == pytest.approx(3 / 0.6)
    assert r1["damage_per_km"] == pytest.approx(27 / 0.6) and not r1["passes_gate"]
    assert per[per["seed"] == 0]["passes_gate"].all()
    s = summ.set_index("map").loc["track"]
    assert s["seeds"] == 2 and s["runs_passing_gate"] == 1 and s["limit_rate"] == pytest.approx(0.625)


def _mech_steps(informative: bool, seed: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    frames = []
    for ep in range(150):
        n = int(rng.integers(20, 50))
        crash = rng.random() < 0.5
        v = rng.uniform(2, 10, size=n)
        t = np.arange(n)
        near = crash & ((n - 1 - t) < 10)
        g = np.where(near, 0.5, 0.1) + 0.01 * rng.normal(size=n) if informative else 0.01 * v
        term = np.array([""] * n, dtype=object)
        term[-1] = "collision" if crash else "off_road"
        frames.append(pd.DataFrame({"condition": "x", "seed": 0, "env": 0, "episode": ep, "t": t, "speed": v, "g": g,
                                    "termination": term}))
    return pd.concat(frames, ignore_index=True)


def test_collision_ahead_marks_the_last_k_steps_of_collision_episodes_only():
    s = pd.DataFrame({"condition": "x", "seed": 0, "env": 0, "episode": [0] * 5 + [1] * 3, "t": [0, 1, 2, 3, 4, 0, 1, 2],
                      "termination": ["", "", "", "", "collision", "", "", "off_road"]})
    assert mechanism.collision_ahead(s, 2).tolist() == [False, False, False, True, True, False, False, False]


def test_mechanism_tells_a_signal_from_a_function_of_speed():
    conds = [SimpleNamespace(name="x", risk=object())]
    inf = mechanism.mechanism(_mech_steps(True), conds, ks=(10,)).iloc[0]
    spd = mechanism.mechanism(_mech_steps(False), conds, ks=(10,)).iloc[0]
    assert inf["auroc_g_k10_at_speed"] > 0.95 and inf["g_var_within_speed"] > 0.9
    assert abs(spd["auroc_g_k10_at_speed"] - 0.5) < 0.05 and spd["g_var_within_speed"] < 0.05
    assert spd["auroc_g_k10"] == pytest.approx(spd["auroc_speed_k10"])  # g = speed / 100 ranks like speed


# ---- the registered ledger's claims (uarl.analysis.ledger) ----


def test_claim5_is_direction_only_when_the_constant_alone_does_as_much():
    a = _pairs(-0.4, seed=3)
    pb = effects.primary(a, "treat", "control", PRE, n_boot=200)
    k = a.replace({"treat": "const"})
    kb = effects.primary(k, "const", "control", PRE, n_boot=200)
    [row] = ledger.registered_headline_claims(None, pb, kb, "src")
    assert row["verdict"].startswith("direction only") and "constant alone" in row["ours"]
    far = _pairs(0.1, seed=4).replace({"treat": "const"})
    [row2] = ledger.registered_headline_claims(None, pb, effects.primary(far, "const", "control", PRE, n_boot=200), "src")
    assert row2["verdict"] == "reproduced"


def test_claim6_verdict_reads_superiority_then_tost():
    eq = effects.primary(_pairs(0.0, noise=0.02), "treat", "control", PRE, n_boot=200)
    [row] = ledger.registered_headline_claims(eq, None, None, "src")
    assert row["verdict"].startswith("not reproduced (equivalent")
    wide = effects.primary(_pairs(0.0, n=5, noise=0.3, seed=5), "treat", "control", PRE, n_boot=200)
    [row] = ledger.registered_headline_claims(wide, None, None, "src")
    assert row["verdict"].startswith("inconclusive")
    [row] = ledger.registered_headline_claims(effects.primary(_pairs(-0.2), "treat", "control", PRE, n_boot=200), None, None, "src")
    assert row["verdict"] == "reproduced"


def test_claim7_is_untested_when_the_positive_control_is_not_detected():
    data = _dose_data({"aware": 1.0})
    model = dose.dose_model(data, ["aware"], ["baseline", "c1", "c2", "c3"], n_boot=200)
    empty = pd.DataFrame(columns=["treatment", "x", "y", "window", "curve", "relative_residual"])
    assert ledger.frontier_model_claim(model, empty, "aware", False, "s")["verdict"].startswith("untested")
    assert ledger.frontier_model_claim(model, empty, "aware", True, "s")["verdict"].startswith("not reproduced")


def test_claim7_reads_the_speed_adjusted_comparison_where_the_fitted_curve_misfits():
    d = _bent_dose_data()
    c2 = d[d["condition"] == "c2"]
    d = pd.concat([d, c2.assign(condition="aware")], ignore_index=True)  # the constant's own states: no signal at all
    dose_runs = ["baseline", "c1", "c2", "c3", "c4"]
    model = dose.dose_model(d, ["aware"], dose_runs, n_boot=200)
    empty = pd.DataFrame(columns=["treatment", "x", "y", "window", "curve", "relative_residual"])
    assert ledger.frontier_model_claim(model, empty, "aware", True, "s")["verdict"] == "reproduced"  # the bend, read as a signal
    fit = dose.dose_fit_check(d, dose_runs).set_index("condition")
    check = {"control": "c2", "fit": fit.loc["c2"], "adjusted": dose.speed_adjusted(d, "aware", "c2", float(model["b"].iloc[0]))}
    row = ledger.frontier_model_claim(model, empty, "aware", True, "s", check)
    assert row["verdict"].startswith("not reproduced (the interval includes no change) (post hoc: the fitted curve misfits")
    assert "speed-adjusted against it +0.0%" in row["ours"]
    assert ledger.frontier_model_claim(model, empty, "aware", False, "s", check)["verdict"].startswith("untested")
    fine = {**check, "fit": fit.loc["c2"].copy()}
    fine["fit"]["misfit"] = False  # without a misfit the pre-registered reading stands
    assert ledger.frontier_model_claim(model, empty, "aware", True, "s", fine)["verdict"] == "reproduced"


def test_claim8_on_bins_relative_to_the_controls_collision_speeds():
    rng = np.random.default_rng(0)
    rows = [{"condition": c, "seed": s, "speed": v} for s in range(6) for c, scale in (("base", 8.0), ("slow", 5.0))
            for v in rng.uniform(0.5, 1.5, 30) * scale]
    row = ledger.relative_bins_claim(pd.DataFrame(rows), "slow", "base", None, "s")
    assert row["verdict"].startswith("reproduced")
    row = ledger.relative_bins_claim(pd.DataFrame(rows), "base", "slow", None, "s")
    assert row["verdict"] == "contradicted"


def test_claim10_needs_the_signal_to_beat_an_uninformative_score():
    inf = _mech_steps(True).rename(columns={"g": "signal"})
    spd = _mech_steps(False).rename(columns={"g": "signal"})
    frames = []
    for seed in range(4):  # four seeds of each
        frames.append(inf.assign(seed=seed, condition="inf"))
        frames.append(spd.assign(seed=seed, condition="spd"))
    s = pd.concat(frames, ignore_index=True)
    assert ledger.low_variance_share_claim(s, "spd", "x")["verdict"].startswith("not reproduced (no better")
    # the informative signal ranks every collision state high: none below the median, nothing missed
    assert not ledger.low_variance_share_claim(s, "inf", "x")["verdict"].startswith("reproduced")


def test_changed_verdicts_are_listed_against_the_first_study():
    first = pd.DataFrame([{"claim": "Fig. 5: the variance rises", "verdict": "reproduced"},
                          {"claim": "Fig. 6: low variance", "verdict": "reproduced"}])
    ours = pd.DataFrame([{"claim": "Fig. 5: the variance rises", "verdict": "reproduced only through the gap ahead", "why": "w"},
                         {"claim": "Fig. 6: low variance", "verdict": "reproduced", "why": "w"}])
    out = ledger.changes(ours, first)
    assert list(out["claim"]) == ["Fig. 5: the variance rises"] and out.iloc[0]["first_study"] == "reproduced"


def test_the_readme_leads_with_the_primary_verdicts_and_the_positive_control(tmp_path):
    """The issue's 'done when': the superiority, TOST and positive-control verdicts are in the README, i.e. in
    the answer block rendered from the answer ``answer.registered`` writes (not only in answer.md)."""
    from uarl import readme

    study = config.load("paper")
    data = _dose_data({"oracle": 0.7})
    model = dose.dose_model(data, ["oracle"], ["baseline", "c1", "c2", "c3"], n_boot=200)
    conds = [SimpleNamespace(name="oracle", kind="positive_control")]
    _, pc_lines = dose.positive_control(data, conds, model, pd.DataFrame(columns=["treatment", "x", "y", "window", "curve"]),
                                      {}, PRE, n_boot=200)
    pairs = _pairs(-0.15)
    base = pairs[pairs["condition"] == "control"].assign(condition="baseline_like")
    base["mean_collision_speed"] *= 1.6
    pairs = pd.concat([pairs, base])
    primaries = [effects.primary(pairs, "treat", c, PRE, n_boot=200) for c in ("control", "baseline_like")]
    second = effects.secondary(_pairs(-0.3, seed=1), [("treat", "control")], n_boot=200)
    text = answer.registered(study=study, primaries=primaries, model=model, pc_lines=pc_lines, second=second,
                     doses=pd.DataFrame(), deploy=None, per_run_deploy=None, mech=None, prereg_state="prereg.md committed",
                     interp_lines=[], planned={"superiority": 33, "tost": 39})
    (tmp_path / "answer.md").write_text(text)
    block = readme.answer_block(tmp_path)
    shown = block.splitlines()
    assert shown[0] == "- protocol: prereg.md committed" and shown[1].startswith(answer.INTERIM)
    assert shown[2] == "- seeds the primary comparison needs at the pre-registered paired spread (sd of the log ratio " \
        f"{study.prereg.pilot_sd_log_ratio:.3g}, 80% power): superiority 33, tost 39"
    assert sum("SUPERIOR" in s for s in shown) == 2 and sum("TOST at" in s for s in shown) == 2
    assert any("positive control oracle" in s and "DETECTS" in s for s in shown)
    assert not any("Holm" in s for s in shown)  # the secondary family stays in answer.md, counted
    n_rest = sum(1 for s in text.splitlines() if s.startswith("- ")) - (len(shown) - 1)
    assert shown[-1].startswith(f"- ... {n_rest} more (the secondary tests") and n_rest > 0
