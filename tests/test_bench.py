"""The benchmark sections run (their numbers are printed and written, never asserted: shared machines)."""

from uarl import bench


def test_the_data_section_builds_its_scenario_from_the_profile():
    res = bench.bench_data(episodes_per_map=1, profile="smoke")
    assert res["data_samples_per_s"] > 0


def test_an_unknown_section_is_refused_by_name(capsys):
    assert bench.main(["nope"]) == 2
    assert "unknown sections ['nope']" in capsys.readouterr().err
