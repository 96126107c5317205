"""The competence reference (expert, IL and random policies on the fixed evaluation episodes): built where
the IL networks are, committed beside a publishing profile's records, read back on a fresh clone."""

import shutil
from types import SimpleNamespace

import pandas as pd
import pytest
from helpers import tiny_il

from uarl import config, pipeline, records
from uarl.artifacts import Artifact, ArtifactError
from uarl.rl import competence


def _study(**competence_params):
    return config.validate({"run": {"duration": 2.0, "seeds": [0]}, "competence": {"episodes_per_map": 1, **competence_params},
                            "conditions": [{"name": "baseline"}]})


def test_the_reference_is_committed_and_read_back_without_the_il_networks(tmp_path):
    il = Artifact(root=tmp_path / "build" / "il", name="il", kind="imitation", params={"seed": 0}, behaviour={"il_network": 1})
    il.ensure(lambda d: tiny_il(d, members=1) and None)
    P = SimpleNamespace(root=tmp_path / "build", records=tmp_path / "results" / "runs", profile="test",
                        require_clean=False, publish=True)
    study = _study()
    built = competence.reference_artifact(SimpleNamespace(study=study, P=P, il=il), progress=False)
    episodes = pd.read_csv(built.path("episodes.csv"))
    assert set(episodes["policy"]) == {"expert", "il", "random"} and len(episodes) == 3 * 3  # 3 maps, 1 episode each
    committed = records.reference_root(P) / built.dir.name
    assert (committed / "episodes.csv").read_bytes() == built.path("episodes.csv").read_bytes()

    fresh = SimpleNamespace(study=study, P=P, il=Artifact(root=tmp_path / "gone", name="il", kind="imitation",
                                                          params={"seed": 0}, behaviour={"il_network": 1}))
    with pytest.raises(ArtifactError, match="names none"):  # no run recorded: the IL identity is unknown
        competence.reference_artifact(fresh)
    records.lock_inputs(study, P.records, {"imitation": pipeline.input_identity(il)})  # what recording a run writes
    shutil.rmtree(tmp_path / "build")  # a fresh clone: no build folder
    read = competence.reference_artifact(fresh)
    assert read.dir == committed and read.key == built.key
    pd.testing.assert_frame_equal(pd.read_csv(read.path("episodes.csv")), episodes)
    with pytest.raises(ArtifactError, match="not there"):  # other parameters: another reference, not committed
        competence.reference_artifact(SimpleNamespace(study=_study(episodes_per_map=2), P=P, il=fresh.il))
    (committed / "episodes.csv").write_text("policy\nforged\n")
    with pytest.raises(ArtifactError, match="not there"):  # a changed file is not that artifact
        competence.reference_artifact(fresh)


def test_a_build_with_the_il_networks_reads_the_committed_reference_of_the_same_identity(tmp_path, monkeypatch):
    """A fresh clone has the committed IL networks (``results/<profile>/upstream``) but no build: 08 reads the
    committed reference of the same identity instead of driving its episodes again; a changed one is rebuilt."""
    il = Artifact(root=tmp_path / "build" / "il", name="il", kind="imitation", params={"seed": 0}, behaviour={"il_network": 1})
    il.ensure(lambda d: tiny_il(d, members=1) and None)
    P = SimpleNamespace(root=tmp_path / "build", records=tmp_path / "results" / "runs", profile="test",
                        require_clean=False, publish=True)
    S = SimpleNamespace(study=_study(), P=P, il=il)
    built = competence.reference_artifact(S, progress=False)
    shutil.rmtree(built.dir)  # the build's copy gone, the committed one and the IL networks there
    calls = []
    real = competence.reference
    monkeypatch.setattr(competence, "reference", lambda *a, **k: calls.append(1) or real(*a, **k))
    read = competence.reference_artifact(S, progress=False)
    assert read.dir == records.reference_root(P) / built.dir.name and read.key == built.key and not calls
    (read.dir / "episodes.csv").write_text("policy\nforged\n")
    again = competence.reference_artifact(S, progress=False)  # not that artifact any more: driven again
    assert calls == [1] and again.dir == built.dir and again.is_valid()


class _FullThrottle:
    """Straight on at full throttle: on the track it meets the curves' edges and the traffic."""

    name = "full throttle"

    def reset(self, env_seed):
        pass

    def __call__(self, obs, env):
        import numpy as np

        return np.array([1.0, 0.0], np.float32)


class _Braking(_FullThrottle):
    name = "brakes"

    def __call__(self, obs, env):
        import numpy as np

        return np.array([-1.0, 0.0], np.float32)


def test_the_anatomy_names_how_each_episode_ended():
    from uarl.procedures import anatomy

    kwargs = {"duration": 8.0}
    plain = competence.evaluate(_FullThrottle(), ["track", "oval"], 3, 32, kwargs)
    e = competence.evaluate(_FullThrottle(), ["track", "oval"], 3, 32, kwargs, anatomy=True)
    # the anatomy only adds columns: the episodes are the same
    pd.testing.assert_frame_equal(e[competence.EPISODE_COLUMNS], plain)
    assert list(e.columns) == competence.EPISODE_COLUMNS + competence.ANATOMY_COLUMNS
    assert (e["braking_steps"] == 0).all() and e["speed_before"].notna().all()
    hit = e["termination"] == "collision"
    assert e.loc[hit, "hit_where"].isin(["ahead", "alongside", "behind"]).all() and e.loc[~hit, "hit_forward"].isna().all()
    names = anatomy.ending(e)
    assert set(names) <= set(anatomy.ENDINGS)
    assert (names[e["termination"] == "off_road"] == "off road").all()
    assert names[hit].str.startswith("hit ").all()
    stopped = competence.evaluate(_Braking(), ["oval"], 1, 32, kwargs, anatomy=True)
    assert stopped["braking_steps"].iloc[0] == competence.ANATOMY_STEPS
    assert anatomy.ending(stopped).tolist() == ["a limit, < 150 m"]  # parked until the time limit
    with pytest.raises(ValueError, match="anatomy=True"):
        anatomy.ending(plain)


def test_the_anatomy_summary_shares_add_up():
    from uarl.procedures import anatomy

    e = pd.DataFrame([
        {"map": "track", "termination": "time", "distance": 200.0, "hit_where": "", "hit_speed": float("nan"),
         "braking_steps": 0, "speed_before": 5.0, "impact_speed": float("nan")},
        {"map": "track", "termination": "collision", "distance": 50.0, "hit_where": "ahead", "hit_speed": 0.0,
         "braking_steps": 3, "speed_before": 8.0, "impact_speed": 4.0},
        {"map": "oval", "termination": "collision", "distance": 80.0, "hit_where": "ahead", "hit_speed": 6.0,
         "braking_steps": 0, "speed_before": 10.0, "impact_speed": 10.0},
        {"map": "oval", "termination": "off_road", "distance": 30.0, "hit_where": "", "hit_speed": float("nan"),
         "braking_steps": 0, "speed_before": 7.0, "impact_speed": float("nan")},
    ])
    t = anatomy.summary(e).set_index("map")
    assert t[anatomy.ENDINGS].sum(axis=1).tolist() == pytest.approx([1.0, 1.0, 1.0])
    assert t.loc["track", "hit a standing object ahead"] == 0.5 and t.loc["oval", "hit a moving vehicle ahead"] == 0.5
    assert t.loc["all", "collisions"] == 2 and t.loc["all", "collisions_braking_last_s"] == 0.5
    assert t.loc["all", "collision_impact_speed"] == pytest.approx(7.0)


def test_the_anatomy_refuses_a_dirty_tree_and_bad_input(monkeypatch, capsys):
    from uarl import artifacts
    from uarl.procedures import anatomy

    assert anatomy.main(["drive2", "x", "--episodes-per-map", "0"]) == 2
    assert "--episodes-per-map=0" in capsys.readouterr().err
    monkeypatch.setattr(artifacts, "dirty_files", lambda: ["uarl/x.py"])
    assert anatomy.main(["drive2", "perception_ddpg"]) == 2
    assert "committed work tree only; uncommitted: uarl/x.py" in capsys.readouterr().err
