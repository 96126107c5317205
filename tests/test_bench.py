"""The benchmark sections run (their numbers are printed and written, never asserted: shared machines)."""

import pytest

from uarl import bench
from uarl.precision import resolve_dtype


def test_the_data_section_builds_its_scenario_from_the_profile():
    res = bench.bench_data(episodes_per_map=1, profile="smoke")
    assert res["data_samples_per_s"] > 0


def test_an_unknown_section_is_refused_by_name(capsys):
    assert bench.main(["nope"]) == 2
    assert "unknown sections ['nope']" in capsys.readouterr().err


def test_the_rl_section_times_the_reference_the_first_study_and_the_profile(tmp_path, monkeypatch):
    import shutil

    from uarl import config

    shutil.copy(config.PARAMS / "smoke.yaml", tmp_path / "first.yaml")
    new = (config.PARAMS / "smoke.yaml").read_text().replace("algo:\n", "algo:\n  name: td3\n  previous_action: true\n", 1)
    assert "  risk_schedule: episode " in new  # smoke pins the second edition's numerics; "second" changes one
    new = new.replace("  risk_schedule: episode ", "  risk_schedule: aligned ", 1)
    (tmp_path / "second.yaml").write_text(new)
    monkeypatch.setattr(config, "PARAMS", tmp_path)
    res = bench.bench_rl(steps=20, warmup=40, reps=1, width=8, profile="second", first="first")
    assert res["rl_new_config"] == "profile second's agent at the defaults' numerics"
    assert set(res["rl_cpu_ms_per_transition"]) == {f"{c}_{k}" for c in ("reference", "v1", "edition2", "new", "perception",
                                                                          "privileged") for k in ("baseline", "aware")}
    # issue 41's observation beside today's, in the same run: its baseline cost over edition2's, and its aware / baseline
    assert res["rl_perception_over_edition2_baseline"] > 0 and res["rl_perception_aware_over_baseline"] > 0
    # "new" is the defaults' numerics, read from uarl.config (the fast path since issue 18), not a copy of them
    numerics = {k: v for k, v in res["rl_new_numerics"].items() if k != "aware_risk"}
    here = resolve_dtype("auto")  # this machine's precision: bf16 where it has bf16 units
    assert numerics == {"algo": {"encoder_compile": True, "encoder_dtype": here}, "run": {"risk_schedule": "aligned"}}
    d = config.Study()
    assert numerics == {s: {f: getattr(getattr(d, s), f) for f in v} for s, v in numerics.items()}
    aware = next(c for c in config.load("second").conditions if c.risk is not None and c.risk.estimator == "mc_dropout")
    risk = res["rl_new_numerics"]["aware_risk"]  # the profile's MC dropout, p and N kept, as the default aware condition runs it
    assert risk["estimator"] == "mc_dropout_fast" and risk["params"]["compile"] is True and risk["params"]["dtype"] == here
    assert (risk["params"]["p"], risk["params"]["N"]) == (aware.risk.params["p"], aware.risk.params["N"])
    assert res["rl_edition2_config"] == "profile second" and res["rl_edition2_speedup_vs_reference"] > 0
    assert all(v[0] > 0 for v in res["rl_cpu_ms_per_transition"].values())


def test_the_edition_cost_model_adds_every_arm_at_its_own_cost():
    ms = {"baseline": 10.0, "uncertainty_aware": 30.0, "constant": 10.0, "oracle": 12.0, "lagrangian": 10.0,
          "from_scratch": 9.0}
    c = bench.edition3_cost(ms, seeds=10, transitions=60_000, cores=2)
    per_seed_ms = 10 + 30 + 5 * 10 + 2 * 12 + 10 + 9  # the runs of one seed: 5 doses, the oracle at 2 gains
    assert c["runs"] == 110 and c["transitions"] == 110 * 60_000
    assert c["cpu_hours"] == pytest.approx(10 * 60_000 * per_seed_ms / 1000 / 3600)
    assert c["wall_hours"] == pytest.approx(c["cpu_hours"] / 2)
    one = bench.edition3_cost(ms, 1, 60_000, cores=64)  # 11 runs on 64 workers: the longest run (the aware one) alone
    assert one["wall_hours"] == pytest.approx(60_000 * 30.0 / 1000 / 3600) == one["longest_run_hours"]
    assert bench.edition3_cost(ms, 1, 60_000, cores=2)["wall_hours"] == pytest.approx(one["cpu_hours"] / 2)
    assert set(bench.edition3_arms()) == set(bench.EDITION3_RUNS)


def test_the_edition_section_times_every_arm_on_the_recipe():
    res = bench.bench_edition3(steps=10, warmup=20, reps=1, width=8, seeds=(2,), clusters=(2,), demo_transitions=60)
    assert set(res["edition3_ms_per_transition"]) == set(bench.EDITION3_RUNS) | set(bench.EDITION3_CANDIDATES)
    assert res["edition3_uncertainty_aware_aligned_over_baseline"] > 0
    prof = res["edition3_mc_profile"]  # width 8: a pass after the stem is a small fraction of the width-32 network's
    assert 0 < prof["mmac_per_pass_after_stem"] < 34.6 and prof["gflops"] > 0 and res["edition3_gflops_for_ratio_2"] > 0
    assert bench.mc_profile(width=32, N=2, reps=1)["mmac_per_pass_after_stem"] == pytest.approx(34.6, abs=0.1)
    assert all(v > 0 for v in res["edition3_ms_per_transition"].values()) and res["edition3_aware_over_baseline"] > 0
    assert res["edition3_cost"]["seeds2_cores2"]["runs"] == 2 * sum(bench.EDITION3_RUNS.values())
