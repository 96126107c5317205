"""``make figures``' runner: which studies it rebuilds with which arguments, and a failing notebook's report."""

from uarl.procedures import figures


def test_the_plan_rebuilds_every_study_with_records_and_restricts_only_the_second_editions_seeds(monkeypatch):
    todo, skipped = figures.plan()
    profiles = [p for p, _ in todo]
    assert profiles[0] == "paper" and set(profiles) | set(skipped) == {"paper", "v1", "paper_sac"} and "v1" in profiles
    assert dict(todo)["v1"] == [["07_results", "--profile", "v1"]]
    todo, _ = figures.plan("[0,1]")
    steps = dict(todo)
    assert steps["v1"] == [["07_results", "--profile", "v1"]]  # the first study's seeds are its own
    if "paper" in steps:
        assert steps["paper"] == [["07_results", "--profile", "paper", "-p", "run.seeds", "[0,1]"],
                                  ["08_competence", "--profile", "paper"]]
    monkeypatch.setattr(figures, "has_records", lambda p: False)
    todo, skipped = figures.plan()
    assert [p for p, _ in todo] == ["v1"] and skipped == ["paper", "paper_sac"]


def test_a_failing_notebook_stops_the_run_and_shows_why(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(figures, "BUILD", tmp_path)
    monkeypatch.setattr(figures, "STUDIES", (("smoke", ("no_such_notebook", "07_results")),))
    monkeypatch.setattr(figures, "ALWAYS", ("smoke",))
    assert figures.main([]) == 1
    err = capsys.readouterr().err
    assert "figures: no_such_notebook at smoke failed (status 2" in err and "no_such_notebook" in (tmp_path / "smoke" / "figures.log").read_text()
    assert figures.main(["--jobs", "0"]) == 2
