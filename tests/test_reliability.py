"""Bad input and hard failures, tried as a new user would: each fails fast, in one line that names the
parameter and what is allowed, and leaves nothing half-written."""

import pytest

from uarl.analysis import examples, ledger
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
    
    rows = [{"claim": "a", "verdict": "reproduced", "source": "steps.parquet"},
            {"claim": "b", "verdict": "reproduced", "source": "figures/table1.csv"}]
    marked = ledger.mark_short(rows, {"baseline": 10, "constant": 9}, {"baseline": 10, "constant": 10})
    assert marked[0]["verdict"] == "interim (constant 9 of 10 seeds): reproduced" and marked[1] == rows[1]
    assert ledger.mark_short(rows, {"baseline": 10}, {"baseline": 10}) == rows
    assert ledger.mark_not_final(rows, "x")[0]["verdict"].startswith("NOT FINAL")


def test_an_experiment_keeps_its_examples_apart_from_the_profiles(tmp_path):
    """07 with an override (another dropout rate, a subset of seeds) selects and reads its examples in a build
    folder named by its runs, never in results/<profile>/examples that the profile's own study commits."""
    from types import SimpleNamespace

    
    P = SimpleNamespace(records=tmp_path / "results" / "p" / "runs", root=tmp_path / "build" / "p")
    runs = [SimpleNamespace(artifact=SimpleNamespace(key=k)) for k in ("a", "b")]
    assert examples.examples_home(P, {}, runs) == tmp_path / "results" / "p" / "examples"
    exp = examples.examples_home(P, {"il.dropout": 0.25}, runs)
    assert exp.parent == tmp_path / "build" / "p" / "examples"
    assert examples.examples_home(P, {"run.seeds": [0]}, runs[:1]) != exp  # another set of runs, another folder
    assert examples.load_examples(exp, runs) == {}  # nothing selected for it yet: no examples, no refusal


def _executed_notebook(path, title: str, stream: str = "", overrides=None):
    import nbformat

    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_markdown_cell(f"# {title}"), nbformat.v4.new_code_cell("x = 1")]
    nb.cells[1].outputs = [nbformat.v4.new_output("stream", name="stderr", text=stream)] if stream else []
    nb.metadata["papermill"] = {"parameters": {"profile": "smoke", "overrides": overrides or {}}}
    path.parent.mkdir(parents=True, exist_ok=True)
    nbformat.write(nb, path)


def test_the_report_shows_progress_as_its_end_state_names_a_run_with_overrides_and_a_broken_notebook(tmp_path, monkeypatch):
    from uarl import paths

    monkeypatch.setattr(paths, "BUILD", tmp_path)
    nbs = tmp_path / "smoke" / "notebooks"
    bar = "".join(f"\rtraining: {i}%|" for i in range(0, 101, 10)) + "\n"
    warn = "/home/someone/.venv/lib/python3.11/site-packages/tqdm/auto.py:21: TqdmWarning: IProgress not found.\n"
    _executed_notebook(nbs / "01_data.ipynb", "01 Data", stream=warn + bar)
    _executed_notebook(nbs / "05_train.p-1234abcd.ipynb", "05 Train", overrides={"run.total_steps": 600})
    index = report.build("smoke")
    page = (index.parent / "01_data.html").read_text()
    assert "training: 100%|" in page and "training: 90%|" not in page  # the end state only
    assert "IProgress" not in page and "/home/someone" not in page
    text = index.read_text()
    assert '<a href="05_train.html">05_train</a>' in text and "run with overrides" in text and "total_steps" in text
    before = {f.name: f.read_bytes() for f in index.parent.iterdir()}
    (nbs / "01_data.ipynb").write_text((nbs / "01_data.ipynb").read_text()[:50])  # a truncated executed notebook
    with pytest.raises(ValueError, match=r"01_data.ipynb: not a readable executed notebook.*the report is unchanged"):
        report.build("smoke")
    assert {f.name: f.read_bytes() for f in index.parent.iterdir()} == before
