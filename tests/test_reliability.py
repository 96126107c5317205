"""Bad input and hard failures, tried as a new user would: each fails fast, in one line that names the
parameter and what is allowed, and leaves nothing half-written."""

import pytest

from uarl import config, notebook, report


@pytest.mark.parametrize("override, says", [
    ({"run.total_steps": 300.0}, "run.total_steps=300.0: an integer is needed, not the float 300.0"),
    ({"conditions": [{"name": "baseline"}, {"name": "a", "l_risk": 0.02,
                                             "risk": {"estimator": "mc_dropout", "params": {"p": 0.3, "N": 20.0}}}]},
     "N=20.0: an integer is needed"),
])
def test_an_integral_float_is_not_an_integer(override, says):
    with pytest.raises(config.ConfigError, match=None) as e:
        config.load("smoke", override)
    assert says in str(e.value)


def test_a_union_parameter_is_described_without_pydantic_internals():
    with pytest.raises(config.ConfigError) as e:
        config.load("smoke", {"algo.ent_coef": "0.1"})
    msg = str(e.value)
    assert "algo.ent_coef='0.1': Input should be 'auto' or a number is needed, not a string" in msg
    assert "function-after" not in msg and " at 0x" not in msg and "literal[" not in msg and len(msg.splitlines()) == 1


def test_the_protocol_check_cannot_be_switched_off_from_the_command_line():
    for name, value in (("prereg.required", False), ("prereg", {"required": False})):
        with pytest.raises(config.ConfigError, match="cannot be switched off"):
            config.set_dotted({}, name, value, "-p")
    spec = {}
    config.set_dotted(spec, "prereg.required", True, "-p")  # asking for the check is fine
    assert spec == {"prereg": {"required": True}}


def test_a_section_given_whole_merges_onto_the_profiles():
    base = config.load("v1")
    s = config.load("v1", {"run.total_steps": 600, "run": {"checkpoint_every": 300}})
    assert (s.run.total_steps, s.run.checkpoint_every, s.run.seeds) == (600, 300, base.run.seeds)
    s = config.load("smoke", {"prereg": {"notes": ["x"]}})
    assert s.prereg.notes == ("x",) or list(s.prereg.notes) == ["x"]
    assert s.prereg.required == config.load("smoke").prereg.required


def test_an_optional_section_takes_dotted_names_and_names_a_typo_in_one_line():
    assert config.load("v1", {"algo.lagrangian.budget": 25}).algo.lagrangian.budget == 25
    with pytest.raises(config.ConfigError) as e:
        config.load("v1", {"algo.lagrangian": {"budget": 25, "budjet": 30}})
    msg = str(e.value)
    assert "algo.lagrangian.budjet=30: unknown parameter (parameters of algo.lagrangian: ['budget'," in msg
    assert len(msg.splitlines()) == 1 and "UnionType" not in msg
    with pytest.raises(config.ConfigError, match="algo.lagrangian.budjet' is not a parameter; parameters of algo.lagrangian"):
        config.load("v1", {"algo.lagrangian.budjet": 25})
    with pytest.raises(config.ConfigError, match="seed.x'.*seed has no sub-parameters"):
        config.load("v1", {"seed.x": 1})


def test_a_parameter_given_twice_on_the_command_line_is_refused(capsys):
    assert notebook.main(["01_data", "--profile", "smoke", "-p", "seed", "1", "-p", "seed", "2"]) == 2
    err = capsys.readouterr().err
    assert "-p seed: given more than once" in err and len(err.strip().splitlines()) == 1


def test_an_unknown_report_profile_is_refused_before_anything_is_written(capsys, tmp_path, monkeypatch):
    from uarl import paths

    monkeypatch.setattr(paths, "BUILD", tmp_path)
    assert report.main(["--profile", "nope"]) == 2
    assert "profile='nope': no params/nope.yaml; allowed: [" in capsys.readouterr().err
    assert not (tmp_path / "nope").exists()


def test_a_kernel_that_dies_is_one_line_and_keeps_the_notebook(tmp_path, monkeypatch, capsys):
    """A kill -9 of the kernel (what an out-of-memory kill does): one line, not nbclient's traceback, and the
    notebook that was running is kept beside the outputs."""
    src = tmp_path / "notebooks"
    src.mkdir()
    (src / "99_die.py").write_text('# %% tags=["parameters"]\nprofile = "smoke"\noverrides = {}\n\n'
                                   '# %%\nimport os, signal\nos.kill(os.getpid(), signal.SIGKILL)\n')
    monkeypatch.setattr(notebook, "NOTEBOOKS", src)
    from uarl import paths

    monkeypatch.setattr(paths, "BUILD", tmp_path / "build")
    assert notebook.main(["99_die", "--profile", "smoke"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "the kernel died" in err[0] and "[notebook: " in err[0], err
    kept = list((tmp_path / "build" / "smoke" / "notebooks").glob("99_die.failed.*.ipynb"))
    assert len(kept) == 1 and str(kept[0]) in err[0]


def test_07_marks_an_analysis_whose_parameters_are_not_the_registered_protocol():
    """paper_sac's committed protocol: final as registered; with the TOST margin changed after the runs (in the
    params file or by -p) the analysis says NOT FINAL instead of quoting the commit as if it were the protocol."""
    from uarl.analysis import prereg
    from uarl.paths import paths

    study, P = config.load("paper_sac"), paths("paper_sac")
    text, final = prereg.protocol_state(study, P, "paper_sac", [])
    assert final and "committed in" in text
    for name, value in (("prereg.equivalence_margin", 0.2), ("prereg", {"equivalence_margin": 0.2}), ("prereg", {"notes": ["x"]})):
        with pytest.raises(config.ConfigError, match="registered profile's protocol .* cannot be overridden"):
            config.load("paper_sac", {name: value})  # by -p never; only by its params file (then NOT FINAL)
    changed = study.model_copy(update={"prereg": study.prereg.model_copy(update={"equivalence_margin": 0.2})})
    text, final = prereg.protocol_state(changed, P, "paper_sac", [])
    assert not final and text.startswith(prereg.NOT_FINAL) and "--check" in text


def test_a_missing_record_marks_every_verdict_that_rests_on_the_runs():
    from uarl.analysis import claims

    rows = [{"claim": "a", "verdict": "reproduced", "source": "steps.parquet"},
            {"claim": "b", "verdict": "reproduced", "source": "figures/table1.csv"}]
    marked = claims.mark_short(rows, {"baseline": 10, "constant": 9}, {"baseline": 10, "constant": 10})
    assert marked[0]["verdict"] == "interim (constant 9 of 10 seeds): reproduced" and marked[1] == rows[1]
    assert claims.mark_short(rows, {"baseline": 10}, {"baseline": 10}) == rows
    assert claims.mark_not_final(rows, "x")[0]["verdict"].startswith("NOT FINAL")


def test_an_experiment_keeps_its_examples_apart_from_the_profiles(tmp_path):
    """07 with an override (another dropout rate, a subset of seeds) selects and reads its examples in a build
    folder named by its runs, never in results/<profile>/examples that the profile's own study commits."""
    from types import SimpleNamespace

    from uarl.analysis import study as st

    P = SimpleNamespace(records=tmp_path / "results" / "p" / "runs", root=tmp_path / "build" / "p")
    runs = [SimpleNamespace(artifact=SimpleNamespace(key=k)) for k in ("a", "b")]
    assert st.examples_home(P, {}, runs) == tmp_path / "results" / "p" / "examples"
    exp = st.examples_home(P, {"il.dropout": 0.25}, runs)
    assert exp.parent == tmp_path / "build" / "p" / "examples"
    assert st.examples_home(P, {"run.seeds": [0]}, runs[:1]) != exp  # another set of runs, another folder
    assert st.load_examples(exp, runs) == {}  # nothing selected for it yet: no examples, no refusal
