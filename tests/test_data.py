import hashlib
from pathlib import Path

import numpy as np
import pytest

from uarl import artifacts
from uarl.scenario import data
from uarl.artifacts import Artifact, ArtifactError


def test_balancing_keeps_all_turns_and_a_fraction_p_of_straight():
    rng = np.random.default_rng(0)
    steering = np.concatenate([rng.uniform(-0.05, 0.05, 50_000), rng.uniform(0.06, 1.0, 5_000)])
    kept = data.balance(steering, 0.05, 0.4, seed=1)
    straight = np.abs(steering) <= 0.05
    assert set(np.flatnonzero(~straight)) <= set(kept)
    frac = np.isin(np.flatnonzero(straight), kept).mean()
    assert abs(frac - 0.4) < 4 * np.sqrt(0.4 * 0.6 / 50_000)
    assert np.array_equal(kept, data.balance(steering, 0.05, 0.4, seed=1))
    assert not np.array_equal(kept, data.balance(steering, 0.05, 0.4, seed=2))
    assert len(data.balance(steering, 0.05, 0.0, 0)) == 5_000
    assert len(data.balance(steering, 0.05, 1.0, 0)) == len(steering)


def test_straight_threshold_does_not_depend_on_the_dtype():
    for dtype in (np.float32, np.float64):
        v = np.array([0.05, -0.05, 0.0501, 0.06, 0.0], dtype=dtype)
        assert data.is_straight(v, 0.05).tolist() == [True, True, False, False, True], dtype
    assert data.is_straight(np.float32(0.05), 0.05) == data.is_straight(np.float64(0.05), 0.05)


@pytest.mark.parametrize("T, p", [(1.0, 0.4), (-0.1, 0.4), (0.05, 1.5)])
def test_bad_balance_parameters(T, p):
    with pytest.raises(ValueError, match="T_straight"):
        data.balance(np.zeros(3), T, p, 0)


def test_bad_collection_parameters():
    with pytest.raises(ValueError, match=r"maps='nowhere'.*allowed"):
        data.CollectConfig(("track", "nowhere"), 1, 64, 0, {})
    with pytest.raises(ValueError, match=r"episodes_per_map=0"):
        data.CollectConfig(("track",), 0, 64, 0, {})
    with pytest.raises(ValueError, match=r"maps: give at least one"):
        data.CollectConfig((), 1, 64, 0, {})


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_same_seed_same_bytes_other_seed_other_data(tmp_path, tiny_collect):
    from dataclasses import replace

    for name, cfg in (("a", tiny_collect), ("b", tiny_collect), ("c", replace(tiny_collect, seed=1))):
        demos = data.collect(cfg, progress=False)
        (tmp_path / name).mkdir()
        data.save(demos, tmp_path / name, data.balance(demos.steering, 0.05, 0.4, 0))
    assert _digest(tmp_path / "a" / data.DEMOS) == _digest(tmp_path / "b" / data.DEMOS)
    assert _digest(tmp_path / "a" / data.SAMPLES) == _digest(tmp_path / "b" / data.SAMPLES)
    assert _digest(tmp_path / "a" / data.DEMOS) != _digest(tmp_path / "c" / data.DEMOS)


def test_workers_do_not_change_the_data(tiny_collect):
    from dataclasses import replace

    one = data.collect(tiny_collect, progress=False)
    two = data.collect(replace(tiny_collect, workers=2), progress=False)
    assert np.array_equal(one.images, two.images) and np.array_equal(one.steering, two.steering)


def _dataset(tmp_path, **params) -> Artifact:
    return Artifact(root=tmp_path, name="demos", kind="dataset", params={"episodes": 1, **params}, behaviour={"scenario": 1, "expert": 1, "demonstrations": 1})


def test_dataset_artifact_round_trips_and_verifies(tmp_path, tiny_collect):
    art = _dataset(tmp_path)
    demos = data.collect(tiny_collect, progress=False)
    art.ensure(lambda d: data.save(demos, d, np.arange(len(demos))))
    man = art.manifest()
    assert set(man["files"]) == {data.DEMOS, data.SAMPLES, data.EPISODES, data.BALANCED}
    assert {"torch", "highway-env", "gymnasium", "pydantic"} <= set(man["packages"]) and man["git_commit"]
    again = data.load(art)
    assert np.array_equal(again.images, demos.images) and again.images.dtype == np.uint8
    assert again.images.shape[1:] == (3, 64, 64)
    made = []
    art.ensure(lambda d: made.append(d))
    assert not made  # valid: reused, not rebuilt


def test_truncated_demos_file_is_refused_naming_the_file(tmp_path, tiny_collect):
    art = _dataset(tmp_path)
    demos = data.collect(tiny_collect, progress=False)
    art.ensure(lambda d: data.save(demos, d, np.arange(len(demos))))
    f = art.path(data.DEMOS)
    f.write_bytes(f.read_bytes()[:1000])
    with pytest.raises(ArtifactError, match=r"demos\.npz.*differs"):
        data.load(art)
    assert not art.is_valid()


def test_a_build_killed_before_its_manifest_leaves_nothing_to_reuse(tmp_path, tiny_collect):
    art = _dataset(tmp_path)

    def half(d):
        (d / data.DEMOS).write_bytes(b"partial")
        raise KeyboardInterrupt  # killed mid-write

    with pytest.raises(KeyboardInterrupt):
        art.ensure(half)
    assert not art.dir.exists() and not art.is_valid()
    with pytest.raises(ArtifactError, match="has not been made"):
        data.load(art)


def test_other_parameters_are_another_artifact_and_nothing_is_deleted(tmp_path, tiny_collect):
    demos = data.collect(tiny_collect, progress=False)
    a, b = _dataset(tmp_path, seed=0), _dataset(tmp_path, seed=1)
    assert a.key != b.key and a.dir != b.dir
    for art in (a, b):
        art.ensure(lambda d: data.save(demos, d, np.arange(3)))
    assert a.is_valid() and b.is_valid()


def test_missing_dataset_names_the_folder(tmp_path):
    with pytest.raises(ArtifactError, match="no dataset artifact at .*demos-"):
        data.load(_dataset(tmp_path / "nothing"))


def test_atomic_write_leaves_no_partial_file(tmp_path):
    target = tmp_path / "x.npz"
    with pytest.raises(RuntimeError):
        with artifacts.atomic_path(target) as tmp:
            tmp.write_bytes(b"half")
            raise RuntimeError("killed")
    assert list(tmp_path.iterdir()) == []


def test_dataset_items_and_batches():
    import torch

    images = np.zeros((3, 3, 32, 32), np.uint8)
    images[1, :, :, :4] = 255
    ds = data.SteeringDataset(images, np.array([0.5, -0.2, 0.1], np.float32))
    assert len(ds) == 3
    x, y = ds[1]
    assert x.shape == (3, 32, 32) and x.dtype == torch.float32 and x.max() == 1.0 and x[:, :, 4:].max() == 0.0
    assert y.shape == (1,) and np.isclose(float(y), -0.2)
    xb, yb = ds.batch(np.array([0, 2]))
    assert xb.shape == (2, 3, 32, 32) and yb.shape == (2, 1) and np.allclose(yb[:, 0].numpy(), [0.5, 0.1])
    with pytest.raises(ValueError, match="3 images but 2"):
        data.SteeringDataset(images, np.zeros(2))
