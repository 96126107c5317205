"""The notebook runner: one-line errors, its own working files per runner, make's stamps, the build path."""

import os
import subprocess
import sys

import pytest

from uarl import notebook, paths


def _cli(*args, env=None, cwd=None):
    return subprocess.run([sys.executable, "-m", "uarl.notebook", *args], capture_output=True, text=True, timeout=300,
                          env={**os.environ, **(env or {})}, cwd=cwd)


def _error_lines(r):
    return [line for line in r.stderr.splitlines() if line.startswith("error:")] + \
           [line for line in r.stderr.splitlines() if line.startswith("Traceback")]


@pytest.mark.parametrize("args, says", [
    (["99_nope", "--profile", "smoke"], "notebook='99_nope': no "),
    (["01_data", "--profile", "params/smoke.yaml"], "profile='params/smoke.yaml'"),
])
def test_a_bad_notebook_or_profile_is_one_line(args, says):
    r = _cli(*args)
    assert r.returncode == 2 and len(_error_lines(r)) == 1 and says in r.stderr, r.stderr


def test_an_error_raised_in_the_kernel_reaches_the_user_as_one_line_naming_what_to_run(tmp_path):
    r = _cli("02_imitation", "--profile", "smoke", env={"UARL_BUILD": str(tmp_path)})
    lines = _error_lines(r)
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert "ArtifactError: no dataset artifact" in lines[0] and "run notebooks/01_data" in lines[0]
    assert "Traceback" not in r.stderr and "[traceback: " in lines[0]  # the traceback is in the failed notebook


def test_a_relative_build_path_is_one_folder_outside_the_sources(tmp_path):
    r = _cli("02_imitation", "--profile", "smoke", env={"UARL_BUILD": "relbuild"}, cwd=tmp_path)
    assert r.returncode == 2
    assert (tmp_path / "relbuild" / "smoke" / "notebooks").is_dir()
    assert not (notebook.NOTEBOOKS / "relbuild").exists()  # the kernel (cwd notebooks/) used the same absolute path


class _FakePapermill:
    """papermill.execute_notebook that copies the input (or fails), to test the runner's bookkeeping."""

    def __init__(self, fail=False):
        self.fail = fail

    def __call__(self, source, output, **kw):
        import shutil

        shutil.copyfile(source, output)
        if self.fail:
            raise RuntimeError("failed in the kernel")


def test_runs_with_overrides_withdraw_makes_stamp_and_runners_keep_their_own_failures(tmp_path, monkeypatch):
    import papermill

    monkeypatch.setattr(paths, "BUILD", tmp_path)
    monkeypatch.setattr(papermill, "execute_notebook", _FakePapermill())
    out = notebook.run("01_data", "smoke", log_output=False)
    assert out.name == "01_data.ipynb" and out.exists()
    over = notebook.run("01_data", "smoke", {"data.episodes_per_map": 1}, log_output=False)
    assert over.name.startswith("01_data.p-") and over.exists()
    assert not out.exists()  # make sees the notebook as not made with the profile's parameters: runs it again
    # another runner's failure (another process) is not deleted by this runner's success
    other = out.parent / "01_data.failed.99999.ipynb"
    other.write_text("{}")
    monkeypatch.setattr(papermill, "execute_notebook", _FakePapermill(fail=True))
    with pytest.raises(RuntimeError) as e:
        notebook.run("01_data", "smoke", log_output=False)
    assert e.value.failed_notebook.name == f"01_data.failed.{os.getpid()}.ipynb" and e.value.failed_notebook.exists()
    monkeypatch.setattr(papermill, "execute_notebook", _FakePapermill())
    notebook.run("01_data", "smoke", log_output=False)
    assert other.exists() and not list(out.parent.glob(".*.running.ipynb")) and not list(out.parent.glob(".*.source.ipynb"))


def test_07_reads_only_tables_published_with_the_studys_parameters(tmp_path):
    """After `03_mc_dropout -p table1.max_eval_samples 50`, a default 07 must not take that Table I."""
    from types import SimpleNamespace


    from uarl import artifacts, config, stages
    from uarl.artifacts import ArtifactError

    P = SimpleNamespace(figures=tmp_path)
    study = config.load("smoke")

    def publish(params_study, overrides, content="p_dropout,N\n0.2,10\n"):
        (tmp_path / "table1_mc_dropout.csv").write_text(content)
        artifacts.write_json(tmp_path / "manifests" / "03_mc_dropout.json", artifacts.manifest(
            "notebook_figures", params_study.model_dump(mode="json"), 0, notebook="03_mc_dropout", overrides=overrides,
            figures={"table1_mc_dropout.csv": artifacts.sha256_file(tmp_path / "table1_mc_dropout.csv")}))

    publish(study, {})
    table, read = stages.published_table(study, P, "03_mc_dropout", "table1_mc_dropout.csv")
    assert list(table.columns) == ["p_dropout", "N"] and read["notebook"] == "03_mc_dropout"
    over = {"table1.max_eval_samples": 50}
    publish(config.load("smoke", over), over)
    with pytest.raises(ArtifactError, match="made with overrides"):
        stages.published_table(study, P, "03_mc_dropout", "table1_mc_dropout.csv")
    publish(config.load("smoke", over), {})  # the same, from a profile whose file says so
    with pytest.raises(ArtifactError, match=r"made with other \['table1'\] parameters"):
        stages.published_table(study, P, "03_mc_dropout", "table1_mc_dropout.csv")
    publish(study, {})
    (tmp_path / "table1_mc_dropout.csv").write_text("p_dropout,N\n0.9,10\n")  # rewritten by something else
    with pytest.raises(ArtifactError, match="not the file"):
        stages.published_table(study, P, "03_mc_dropout", "table1_mc_dropout.csv")
    # a different study section that 03 does not depend on does not matter
    publish(study, {})
    assert stages.published_table(config.load("smoke", {"results.n_boot": 7}), P, "03_mc_dropout", "table1_mc_dropout.csv")
