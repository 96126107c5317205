import numpy as np
import pandas as pd
import pytest

from uarl import artifacts


def test_npz_is_byte_reproducible_and_loads(tmp_path):
    a = {"x": np.arange(10, dtype=np.int16), "y": np.ones((2, 3), np.float32)}
    artifacts.save_npz(tmp_path / "a.npz", **a)
    artifacts.save_npz(tmp_path / "b.npz", **a)
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    with np.load(tmp_path / "a.npz") as z:
        assert np.array_equal(z["x"], a["x"]) and z["y"].dtype == np.float32


def test_manifest_records_what_made_it(tmp_path):
    m = artifacts.manifest("thing", {"a": 1}, seed=7)
    assert m["params"] == {"a": 1} and m["seed"] == 7 and m["git_commit"]
    assert {"python", "torch", "numpy"} <= set(m["packages"])
    a = artifacts.Artifact(root=tmp_path, name="thing", kind="thing", params={"a": 1}, seed=7)
    man = a.ensure(lambda d: (d / "x.txt").write_text("hello"))
    assert man["params"] == {"a": 1} and man["key"] == a.key and man["files"] == {"x.txt": artifacts.sha256_file(a.path("x.txt"))}
    assert a.dir.name == f"thing-{a.key}" and not a.staging.exists()
    assert artifacts.Artifact(root=tmp_path, name="thing", kind="thing", params={"a": 2}).key != a.key
    import os
    assert man["machine"]["cores"] == os.cpu_count() and man["machine"]["arch"]


def test_the_machine_is_recorded_but_not_part_of_the_identity(tmp_path, monkeypatch):
    a = artifacts.Artifact(root=tmp_path / "a", name="thing", kind="thing", params={"a": 1}, seed=7)
    a.ensure(lambda d: (d / "x.txt").write_text("hello"))
    monkeypatch.setattr(artifacts, "machine", lambda: {"cpu": "elsewhere", "cores": 64, "arch": "x86_64"})
    b = artifacts.Artifact(root=tmp_path / "b", name="thing", kind="thing", params={"a": 1}, seed=7)
    man = b.ensure(lambda d: (d / "x.txt").write_text("hello"))
    assert man["machine"]["cpu"] == "elsewhere" and b.key == a.key and a.is_valid()


def test_tables_are_written_as_csv_and_markdown(tmp_path):
    df = pd.DataFrame({"p": [0.2, 0.3], "N": [10, 20], "MSE": [0.1234567, np.nan]}).set_index(["p", "N"])
    artifacts.write_table(df, tmp_path, "t")
    md = (tmp_path / "t.md").read_text().splitlines()
    assert md[0] == "| p | N | MSE |" and md[2] == "| 0.2 | 10 | 0.1235 |" and md[3] == "| 0.3 | 20 |  |"
    back = pd.read_csv(tmp_path / "t.csv")
    assert list(back.columns) == ["p", "N", "MSE"]


def test_a_tree_edited_during_a_clean_build_leaves_no_manifest(tmp_path, monkeypatch):
    from uarl import artifacts as A

    states = iter([[], ["README.md"]])  # clean when the build starts, edited before its manifest
    monkeypatch.setattr(A, "dirty_files", lambda: next(states))
    art = A.Artifact(root=tmp_path, name="x", kind="test", params={}, profile="paper", require_clean=True)
    with pytest.raises(A.ArtifactError, match="dirty work tree"):
        art.ensure(lambda d: (d / "f.txt").write_text("1"))
    assert not art.is_valid() and not art.dir.exists()


def test_the_one_figure_writer_writes_atomically_the_format_of_its_suffix(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def fig():
        f, ax = plt.subplots(figsize=(2, 2))
        ax.plot([0, 1], [1, 0])
        return f

    png = artifacts.write_figure(fig(), tmp_path / "a.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and not list(tmp_path.glob(".*"))
    pdf = artifacts.write_figure(fig(), tmp_path / "a.pdf", stamp_free=True)
    assert pdf.read_bytes()[:5] == b"%PDF-"
    again = artifacts.write_figure(fig(), tmp_path / "b.pdf", stamp_free=True)
    assert again.read_bytes() == pdf.read_bytes()  # no date in it: the same figure, the same bytes
    assert plt.get_fignums() == []  # each closed after writing
    f = fig()
    with pytest.raises(ValueError):
        artifacts.write_figure(f, tmp_path / "c.nosuchformat")
    assert not (tmp_path / "c.nosuchformat").exists() and not list(tmp_path.glob(".*"))
    plt.close(f)


def test_a_committed_result_names_the_commit_it_was_started_from(monkeypatch):
    """``require_committed`` returns the clean commit that a procedure's manifest names, so an edit made while the
    procedure runs does not leave the record naming a dirty tree."""
    monkeypatch.setattr(artifacts, "dirty_files", lambda: [])
    monkeypatch.setattr(artifacts, "git_commit", lambda: "abc1234")
    commit = artifacts.require_committed("results/x")
    monkeypatch.setattr(artifacts, "git_commit", lambda: "abc1234-dirty")  # a file edited meanwhile
    assert commit == "abc1234" and artifacts.manifest("k", {}, None, git_commit=commit)["git_commit"] == "abc1234"
    monkeypatch.setattr(artifacts, "dirty_files", lambda: ["README.md"])
    with pytest.raises(artifacts.ArtifactError, match="committed work tree only; uncommitted: README.md"):
        artifacts.require_committed("results/x")
