"""A run's identity and its records: a committed record stands in for its run (and only for it), runs are
found from their records by identity, upstream artifacts are identified by content."""

from types import SimpleNamespace

import pandas as pd
import pytest
from helpers import il_artifacts, run_paths, tiny_il, tiny_study

from uarl import pipeline
from uarl.rl import logs
from uarl.rl import train as rl
from uarl.artifacts import Artifact, ArtifactError


def test_logs_are_read_for_exactly_the_named_runs(tmp_path):
    short = tiny_study(conditions=[{"name": "baseline"}], run={"total_steps": 100})
    leftover = tiny_study(conditions=[{"name": "baseline"}], run={"total_steps": 120})
    P = run_paths(tmp_path)
    [s_short] = rl.specs(short, P)
    [s_left] = rl.specs(leftover, P)
    rl.run(s_left, threads=1)  # a leftover of other parameters
    with pytest.raises(ArtifactError, match=r"runs \['baseline_seed3'\] are missing"):
        logs.load_logs([s_short])
    rl.run(s_short, threads=1)
    assert s_left.artifact.is_valid() and s_short.artifact.is_valid()  # nothing of another identity deleted
    ep, _ = logs.load_logs([s_short])
    assert ep["end_step"].max() <= 100


def test_a_committed_record_stands_in_for_its_run_and_only_for_it(tmp_path):
    from uarl import records

    P = SimpleNamespace(profile="test", rl=tmp_path / "rl", records=tmp_path / "results" / "runs", require_clean=False)
    study = tiny_study(conditions=[{"name": "baseline"}], run={"total_steps": 100})
    [spec] = rl.specs(study, P)
    assert records.source(spec) is None and not records.is_recorded(spec)
    with pytest.raises(ArtifactError, match="no ddpg_run artifact"):
        records.export(spec)
    rl.run(spec, threads=1)
    ep_built, _ = logs.load_logs([spec])
    d = records.export(spec)
    assert sorted(f.name for f in d.iterdir()) == sorted(records.RECORD_FILES)  # no model, checkpoint or frames
    # built and recorded: the logs read are the record's (a run retrained elsewhere only for its model keeps them)
    assert spec.artifact.is_valid() and records.source(spec) == d
    import shutil

    shutil.rmtree(spec.artifact.dir)  # a fresh machine: only the committed record is there
    assert records.source(spec) == d
    ep, _ = logs.load_logs([spec])
    pd.testing.assert_frame_equal(ep, ep_built)
    assert len(logs.load_steps([spec])) == ep["length"].sum()
    # another identity (other parameters) does not take this record
    [other] = rl.specs(tiny_study(conditions=[{"name": "baseline"}], run={"total_steps": 120}), P)
    assert other.artifact.dir.name != spec.artifact.dir.name and records.source(other) is None
    # a changed log is not silently used
    (d / rl.EPISODES).write_text((d / rl.EPISODES).read_text().replace(",collision,", ",time,", 1) + "\n")
    assert records.source(spec) is None
    with pytest.raises(ArtifactError, match=r"runs \['baseline_seed3'\] are missing.*no record under"):
        logs.load_logs([spec])


def test_runs_are_found_from_their_records_alone_by_their_identity(tmp_path):
    """A fresh clone has no IL artifact to hash: a record is taken when the key computed from this
    study's parameters and code and the inputs the record names equals the record's key."""
    import shutil

    from uarl import records

    P = SimpleNamespace(profile="test", rl=tmp_path / "rl", records=tmp_path / "results" / "runs", require_clean=False)
    study = tiny_study(run={"total_steps": 100, "seeds": [3, 4]},
                   conditions=[{"name": "baseline"}, {"name": "constant", "l_risk": 0.05, "risk": {"estimator": "constant"}}])
    il, cal = il_artifacts(tmp_path)
    runs = rl.specs(study, P, il, cal)
    for r in runs:
        rl.run(r, threads=1)
        records.export(r)
    for r in runs:
        shutil.rmtree(r.artifact.dir)
    found = records.recorded_specs(study, P)
    assert [f.artifact.key for f in found] == [r.artifact.key for r in runs]
    assert [(f.condition.name, f.seed) for f in found] == [(r.condition.name, r.seed) for r in runs]
    pd.testing.assert_frame_equal(logs.load_logs(found)[0], logs.load_logs(runs)[0])
    # other parameters (a longer run) match no record: a clear error naming the runs
    longer = tiny_study(run={"total_steps": 120, "seeds": [3, 4]}, conditions=[{"name": "baseline"}])
    with pytest.raises(ArtifactError, match=r"no committed record .* \['baseline_seed3', 'baseline_seed4'\]"):
        records.recorded_specs(longer, P)
    # a study in progress: the runs recorded so far; more seeds than recorded are left out, not an error ...
    more = tiny_study(run={"total_steps": 100, "seeds": [3, 4, 5]}, conditions=study.model_dump()["conditions"])
    assert [(f.condition.name, f.seed) for f in records.some_recorded_specs(more, P)] == [(r.condition.name, r.seed) for r in runs]
    assert records.some_recorded_specs(longer, P) == []
    (records.record_dir(runs[1]) / rl.EPISODES).write_text("corrupt\n")  # ... but a record that does not verify is
    with pytest.raises(ArtifactError, match="episodes.csv"):
        records.some_recorded_specs(more, P)


def test_a_run_identifies_the_il_networks_by_their_weights_not_their_file_bytes(tmp_path):
    """Retraining the IL networks on another machine gives bit-identical weights in files with other
    bytes (torch.save archives carry the temporary file's name; histories hold wall times): the runs
    keep their identity, so committed records stay valid. Other weights: another identity."""
    def il_artifact(root, seed=0, seconds=1.0):
        a = Artifact(root=root, name="il", kind="imitation", params={"seed": 0}, behaviour={"il_network": 1})

        def make(d):
            tiny_il(d, members=1, seed=seed)
            (d / "history_0.csv").write_text(f"epoch,seconds\n1,{seconds}\n")

        a.ensure(make)
        return a

    a, b = il_artifact(tmp_path / "a"), il_artifact(tmp_path / "b", seconds=2.5)
    c = il_artifact(tmp_path / "c", seed=1)
    assert a.content_hash != b.content_hash  # other bytes ...
    assert pipeline.input_identity(a) == pipeline.input_identity(b)  # ... the same networks
    assert pipeline.input_identity(c) != pipeline.input_identity(a)  # other weights
    study = tiny_study(conditions=[{"name": "baseline"}], algo={"encoder": "il_features"})
    [ra] = rl.specs(study, run_paths(tmp_path / "ra"), a, None)
    [rb] = rl.specs(study, run_paths(tmp_path / "rb"), b, None)
    [rc] = rl.specs(study, run_paths(tmp_path / "rc"), c, None)
    assert ra.artifact.key == rb.artifact.key != rc.artifact.key


def test_records_only_readers_take_the_inputs_the_study_names_never_the_newest(tmp_path):
    """An experiment with another IL network (-p il.dropout 0.25) records its runs beside the study's:
    the unchanged study still reads exactly its own records (the experiment's are ignored and
    counted), and the experiment reads its own."""
    import shutil

    from uarl import records

    P = SimpleNamespace(profile="test", rl=tmp_path / "rl", records=tmp_path / "results" / "runs", require_clean=False)
    conditions = [{"name": "baseline"}, {"name": "aware", "l_risk": 0.05, "risk": {"estimator": "mc_dropout", "params": {"N": 4}}}]
    study = tiny_study(run={"total_steps": 80, "seeds": [3]}, algo={"encoder": "il_features"}, conditions=conditions)
    experiment = tiny_study(run={"total_steps": 80, "seeds": [3]}, algo={"encoder": "il_features"}, conditions=conditions,
                        il={"dropout": 0.25})
    made = {}
    for name, s, seed in (("study", study, 0), ("experiment", experiment, 1)):  # the experiment's records are newer
        il, cal = il_artifacts(tmp_path / name, seed=seed)
        made[name] = rl.specs(s, P, il, cal)
        for r in made[name]:
            rl.run(r, threads=1)
            records.export(r)
            shutil.rmtree(r.artifact.dir)
    said = []
    found = records.recorded_specs(study, P, say=said.append)
    assert [f.artifact.key for f in found] == [r.artifact.key for r in made["study"]]
    assert said and "ignored 2 record(s)" in said[0]
    assert [f.artifact.key for f in records.recorded_specs(experiment, P, say=said.append)] == \
        [r.artifact.key for r in made["experiment"]]
    # a study whose upstream parameters never recorded a run: refused by name, nothing guessed
    with pytest.raises(ArtifactError, match=r"inputs\.json names no inputs for this study's data, IL and calibration"):
        records.recorded_specs(tiny_study(run={"total_steps": 80, "seeds": [3]}, algo={"encoder": "il_features"},
                                      conditions=conditions, il={"dropout": 0.2}), P)


def test_committed_upstream_artifacts_stand_in_for_another_machines_rebuild(tmp_path):
    """The IL networks and calibration the runs read are committed beside the records; a machine whose
    dataset (and so IL key) differs reads them, its runs keep their keys, and a corrupt copy is refused."""
    import shutil

    from uarl import records, stages

    study = tiny_study(run={"total_steps": 80, "seeds": [3]}, algo={"encoder": "il_features"},
                   conditions=[{"name": "baseline"}, {"name": "constant", "l_risk": 0.05, "risk": {"estimator": "constant"}}])
    P = SimpleNamespace(profile="test", rl=tmp_path / "rl", records=tmp_path / "results" / "runs", require_clean=False,
                        data=tmp_path / "data", imitation=tmp_path / "il", calibration=tmp_path / "cal")

    def dataset(content: bytes) -> Artifact:
        a = Artifact(root=tmp_path / f"data-{content.decode()}", name="demos", kind="dataset", params={"c": content.decode()})
        a.ensure(lambda d: (d / "demos.npz").write_bytes(content))
        return a

    data_a = dataset(b"machine-a")
    il = pipeline.imitation(study, P, data_a)
    il.ensure(lambda d: tiny_il(d, members=1) and None)
    cal = pipeline.calibration(study, P, data_a, il)
    cal.ensure(lambda d: [shutil.copy(f, d) for f in (il.dir / "calibration").iterdir()])
    runs_a = rl.specs(study, P, il, cal)
    records.publish_upstream(study, P.records, il, cal)
    # machine B: its own dataset (other content), no IL networks or calibration built
    S = object.__new__(stages.Stages)
    S.study, S.P = study, P
    S.__dict__["dataset"] = dataset(b"machine-b")
    shutil.rmtree(il.dir)
    shutil.rmtree(cal.dir)
    assert S.il.root == records.upstream_root(P.records) and S.il.is_valid() and S.calib.is_valid()
    runs_b = pipeline.specs(study, P, S.il, S.calib)
    assert [r.artifact.key for r in runs_b] == [r.artifact.key for r in runs_a]  # machine A's records are this machine's
    assert records.committed_upstream(tiny_study(algo={"encoder": "il_features"}, il={"dropout": 0.25}), P.records, "imitation") is None
    # another profile with the same upstream key (its own records folder, no upstream of its own) reads these
    other = tmp_path / "sac" / "runs"
    assert records.committed_upstream(study, other, "imitation").dir == S.il.dir
    assert records.committed_upstream(tiny_study(algo={"encoder": "il_features"}, il={"dropout": 0.25}), other, "imitation") is None
    member = next(records.upstream_root(P.records).glob("il-*/member_0.pt"))
    member.write_bytes(member.read_bytes()[:-10] + b"0123456789")
    with pytest.raises(ArtifactError, match=r"member_0\.pt: content differs"):
        records.committed_upstream(study, P.records, "imitation")

