"""The benchmark sections run (their numbers are printed and written, never asserted: shared machines)."""

from uarl import bench


def test_the_data_section_builds_its_scenario_from_the_profile():
    res = bench.bench_data(episodes_per_map=1, profile="smoke")
    assert res["data_samples_per_s"] > 0


def test_an_unknown_section_is_refused_by_name(capsys):
    assert bench.main(["nope"]) == 2
    assert "unknown sections ['nope']" in capsys.readouterr().err


def test_the_rl_section_times_the_reference_the_first_study_and_the_chosen_configuration(tmp_path, monkeypatch):
    from uarl.rl import tuning

    chosen = tmp_path / "chosen.yaml"
    chosen.write_text("config: test/td3\noverrides: {algo.name: td3, algo.previous_action: true}\n"
                      "speed: {run.risk_schedule: aligned}\nestimator_params: {fold_bn: true, N: 4}\n")
    monkeypatch.setattr(tuning, "CHOSEN", chosen)
    res = bench.bench_rl(steps=20, warmup=40, reps=1, width=8, profile="smoke")
    assert res["rl_new_config"] == "test/td3"
    assert set(res["rl_cpu_ms_per_transition"]) == {f"{c}_{k}" for c in ("reference", "v1", "new") for k in ("baseline", "aware")}
    assert all(v[0] > 0 for v in res["rl_cpu_ms_per_transition"].values())
