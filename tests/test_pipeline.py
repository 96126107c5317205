"""Artifact identities: what changes an artifact's key, and what does not."""

from types import SimpleNamespace

import pytest

from uarl import artifacts, config, pipeline
from uarl.artifacts import Artifact


def _P(tmp_path):
    return SimpleNamespace(profile="t", data=tmp_path / "data", imitation=tmp_path / "il", mc=tmp_path / "mc",
                           calibration=tmp_path / "cal", risk_study=tmp_path / "rs", rl=tmp_path / "rl", require_clean=False)


def _fake(tmp_path, name, content: bytes) -> Artifact:
    a = Artifact(root=tmp_path / "inputs", name=name, kind="x", params={"content": content.decode()})
    a.ensure(lambda d: (d / "f.bin").write_bytes(content))
    return a


def test_the_heldout_map_is_one_parameter_and_part_of_the_il_identity(tmp_path):
    P = _P(tmp_path)
    data = _fake(tmp_path, "data", b"abc")
    a = pipeline.imitation(config.load("smoke"), P, data)
    b = pipeline.imitation(config.load("smoke", {"env.heldout_map": "oval", "env.train_maps": ["track", "large"]}), P, data)
    assert a.key != b.key  # 03 can never read an IL network trained with another held-out map


def test_identity_follows_input_content_not_paths(tmp_path):
    P = _P(tmp_path)
    study = config.load("smoke")
    d1, d2 = _fake(tmp_path, "d1", b"one"), _fake(tmp_path, "d2", b"two")
    assert pipeline.imitation(study, P, d1).key != pipeline.imitation(study, P, d2).key
    assert pipeline.imitation(study, P, d1).key == pipeline.imitation(study, P, d1).key
    # parameters that do not change the content do not change the identity
    assert pipeline.dataset(study, P).key == pipeline.dataset(config.load("smoke", {"data.workers": 1}), P).key
    assert pipeline.dataset(study, P).key != pipeline.dataset(config.load("smoke", {"data.p_straight": 0.5}), P).key


def test_identity_follows_declared_behaviour_versions_not_source(tmp_path, monkeypatch):
    from uarl import behaviour

    P = _P(tmp_path)
    study = config.load("smoke")
    a = pipeline.dataset(study, P).key
    c = pipeline.imitation(study, P, _fake(tmp_path, "d1", b"one")).key
    v, what = behaviour.COMPONENTS["expert"]
    monkeypatch.setitem(behaviour.COMPONENTS, "expert", (v + 1, what))
    b = pipeline.dataset(study, P)
    assert b.key != a and b.behaviour["expert"] == v + 1
    assert pipeline.imitation(study, P, _fake(tmp_path, "d1", b"one")).key == c  # the IL training does not use the expert
    with pytest.raises(KeyError, match="not a declared behaviour component"):
        behaviour.versions(["rewrd"])


def test_a_corrupt_manifest_or_changed_file_is_never_reused(tmp_path):
    a = _fake(tmp_path, "d", b"xyz")
    assert a.is_valid() and a.is_valid()  # the second check uses the verified stamp
    import os

    st = (a.dir / "f.bin").stat()
    (a.dir / "f.bin").write_bytes(b"xyZ")  # same size; a different modification time
    os.utime(a.dir / "f.bin", ns=(st.st_atime_ns, st.st_mtime_ns + 1))
    with pytest.raises(artifacts.ArtifactError, match=r"f\.bin: content differs"):
        a.manifest()
    (a.dir / artifacts.MANIFEST).write_text("{not json")
    with pytest.raises(artifacts.ArtifactError, match="corrupt manifest"):
        a.manifest()
    made = []
    a.ensure(lambda d: made.append((d / "f.bin").write_bytes(b"xyz")))
    assert made and a.is_valid()  # rebuilt under the same identity


def test_the_risk_study_names_the_dataset_exactly_where_a_signal_reads_it(tmp_path):
    P = _P(tmp_path)
    il, cal = _fake(tmp_path, "il", b"il"), _fake(tmp_path, "cal", b"cal")
    d1, d2 = _fake(tmp_path, "d1", b"one"), _fake(tmp_path, "d2", b"two")
    without = config.load("smoke", {"risk_study.signals": [{"estimator": "mc_dropout"}]})
    assert pipeline.risk_study(without, P, d1, il, cal).key == pipeline.risk_study(without, P, d2, il, cal).key
    assert "dataset" not in pipeline.risk_study(without, P, d1, il, cal).inputs
    dens = config.load("smoke", {"risk_study.signals": [{"estimator": "mc_dropout"}, {"estimator": "mahalanobis"}]})
    a, b = pipeline.risk_study(dens, P, d1, il, cal), pipeline.risk_study(dens, P, d2, il, cal)
    assert a.key != b.key and a.inputs["dataset"] == d1.content_hash  # the density's fit reads the training images
    assert "estimator.mahalanobis" in a.behaviour
    runs = []
    assert pipeline.policy_signals(dens, P, il, cal, runs, d1).key != pipeline.policy_signals(dens, P, il, cal, runs, d2).key
    with pytest.raises(ValueError, match="reads the dataset"):
        pipeline.policy_signals(dens, P, il, cal, runs)


def test_the_affordance_set_enters_the_perception_and_privileged_identities_and_ego_keeps_every_key(tmp_path):
    P = _P(tmp_path)
    P.root = tmp_path
    ego, lane = config.load("smoke"), config.load("smoke", {"perception.affordances": "lane"})
    assert "affordances" not in pipeline.perception_params(ego)  # every committed perception key unchanged
    assert pipeline.perception(ego, P).key != pipeline.perception(lane, P).key
    assert "affordances.lane" in pipeline.perception(lane, P).behaviour
    priv = {"algo.encoder": "privileged"}
    a, b = config.load("smoke", priv), config.load("smoke", {**priv, "perception.affordances": "lane"})
    c = a.conditions[0]
    assert "affordances" not in pipeline.rl_run_params(a, c, 0)
    assert pipeline.rl_run(a, P, c, 0, {}).key != pipeline.rl_run(b, P, c, 0, {}).key
    with pytest.raises(Exception, match="affordances"):
        config.load("smoke", {"perception.affordances": "world"})
