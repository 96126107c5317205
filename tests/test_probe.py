"""The observation probe (uarl.procedures.probe): linear read-outs find what an input carries and nothing else."""

import numpy as np
import pandas as pd
import pytest

from uarl.procedures import probe


def _rows(n_episodes=10, per=40, seed=0):
    rng = np.random.default_rng(seed)
    n = n_episodes * per
    return pd.DataFrame({"episode_id": np.repeat(np.arange(n_episodes), per), "lateral_offset": rng.normal(0, 1, n),
                         "gap": rng.uniform(2, 80, n), "ttc": rng.uniform(0.5, 10, n), "others_in_view": rng.integers(0, 3, n),
                         "steering": rng.normal(0, 0.3, n)})


def test_a_read_out_finds_what_an_input_encodes_and_not_what_it_does_not():
    rows = _rows()
    rng = np.random.default_rng(1)
    n = len(rows)
    carrying = np.column_stack([rows["lateral_offset"], np.minimum(rows["gap"], probe.GAP_CAP), rows["ttc"],
                                rows["others_in_view"], rows["steering"], rng.normal(size=(n, 5))])
    noise = rng.normal(size=(n, 10))
    t = probe.probe(rows, {"carrying": carrying + 0.05 * rng.normal(size=carrying.shape), "noise": noise}, folds=5)
    assert list(t.index) == list(probe.TARGETS) and set(t["metric"]) == {"R2", "AUROC"}
    q, e = t[(t["kind"] == "quantity") & (t.index != "abs_lateral_offset")], t[t["kind"] == "event"]
    assert (q["carrying"] > 0.9).all() and (q["noise"] < 0.05).all()
    assert (e["carrying"] > 0.9).all() and (e["noise"] - 0.5).abs().max() < 0.1
    # |lateral offset| is not linear in the offset: the read-out says so instead of inventing it
    assert t.loc["abs_lateral_offset", "carrying"] < 0.2


def test_pixels_pool_to_the_mean_of_each_block_and_bad_input_is_refused():
    img = np.zeros((1, 3, 64, 64), np.uint8)
    img[0, 0, :4, :4] = 255
    x = probe.pooled_pixels(img)
    assert x.shape == (1, 3 * 16 * 16) and x[0, 0] == 1.0 and x[0, 1:].sum() == 0
    with pytest.raises(ValueError, match="not a multiple of the pooled size 16"):
        probe.pooled_pixels(np.zeros((1, 3, 60, 60), np.uint8))
    with pytest.raises(ValueError, match="at least folds=5"):
        probe.probe(_rows(n_episodes=3), {"x": np.zeros((120, 2))}, folds=5)
    with pytest.raises(ValueError, match="input 'x': 3 rows for 400 states"):
        probe.probe(_rows(), {"x": np.zeros((3, 2))})
    with pytest.raises(ValueError, match="target 'target': kind='class': allowed 'quantity', 'event'"):
        probe.readout(np.zeros((4, 1)), np.zeros(4), "class", np.arange(4), 2)


def test_the_probe_drives_the_simulator_and_writes_its_table_and_manifest(tmp_path):
    """At smoke scale end to end: real rollouts of the perturbed expert, a real (tiny) IL network's features, the files."""
    import json

    from helpers import il_artifacts

    il, _ = il_artifacts(tmp_path)
    t = probe.run("smoke", episodes_per_map=2, folds=2, workers=1, out=tmp_path / "out", require_clean=False, il=il)
    assert {"il_features", "il_features_2x2", "pixels"} <= set(t.columns) and t["states"].iloc[0] > 20
    assert np.isfinite(t.loc["expert_steering", ["il_features", "il_features_2x2", "pixels"]].astype(float)).all()
    man = json.loads((tmp_path / "out" / "feature_probe.json").read_text())
    assert set(man["files"]) == {"feature_probe.csv", "feature_probe.md"} and man["imitation"] == il.content_hash
    assert man["states"] == t["states"].iloc[0] and man["episodes"] == 4


def test_grid_one_is_exactly_what_the_agents_see_and_grid_two_keeps_the_quarters(tmp_path):
    from helpers import il_artifacts

    from uarl.rl.encoder import ILFeatures

    il, _ = il_artifacts(tmp_path)
    imgs = (np.random.default_rng(0).random((5, 3, 64, 64)) * 255).astype(np.uint8)
    one, two = probe.features_of(imgs, il.dir, chunk=2), probe.features_of(imgs, il.dir, grid=2, chunk=2)
    enc = ILFeatures(il.dir, "cpu")
    assert np.array_equal(one, np.concatenate([enc(imgs[i:i + 2]) for i in range(0, 5, 2)]))  # the same batches: exact
    np.testing.assert_allclose(one, enc(imgs), rtol=1e-5, atol=1e-7)  # one batch of 5: oneDNN may round otherwise (AMD)
    assert two.shape == (5, 4 * one.shape[1])
    np.testing.assert_allclose(two.reshape(5, -1, 4).mean(axis=2), one, rtol=1e-4, atol=1e-6)  # the quarters' mean


def test_the_one_svd_ridge_path_is_sklearns_ridge_at_every_penalty():
    from sklearn.linear_model import Ridge
    from sklearn.preprocessing import StandardScaler

    rng = np.random.default_rng(3)
    X, Y, Xte = rng.normal(size=(80, 12)) * rng.uniform(0.1, 5, 12), rng.normal(size=(80, 2)), rng.normal(size=(7, 12))
    path = probe._ridge_path(X, Y, Xte)
    sc = StandardScaler().fit(X)
    for i, a in enumerate(probe.ALPHAS):
        np.testing.assert_allclose(path[i], Ridge(alpha=a).fit(sc.transform(X), Y).predict(sc.transform(Xte)), rtol=1e-6, atol=1e-8)
