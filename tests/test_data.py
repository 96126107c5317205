import hashlib
from pathlib import Path

import numpy as np
import pytest

from uarl import artifacts, data


def test_balancing_keeps_all_turns_and_a_fraction_p_of_straight():
    rng = np.random.default_rng(0)
    steering = np.concatenate([rng.uniform(-0.05, 0.05, 50_000), rng.uniform(0.06, 1.0, 5_000)])
    kept = data.balance(steering, data.BalanceConfig(T_straight=0.05, p_straight=0.4, seed=1))
    straight = np.abs(steering) <= 0.05
    assert set(np.flatnonzero(~straight)) <= set(kept)
    frac = np.isin(np.flatnonzero(straight), kept).mean()
    assert abs(frac - 0.4) < 4 * np.sqrt(0.4 * 0.6 / 50_000)
    assert np.array_equal(kept, data.balance(steering, data.BalanceConfig(0.05, 0.4, seed=1)))
    assert not np.array_equal(kept, data.balance(steering, data.BalanceConfig(0.05, 0.4, seed=2)))
    assert len(data.balance(steering, data.BalanceConfig(0.05, 0.0))) == 5_000
    assert len(data.balance(steering, data.BalanceConfig(0.05, 1.0))) == len(steering)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"T_straight": 1.0}, r"T_straight=1.0.*\[0, 1\)"),
        ({"T_straight": -0.1}, r"T_straight=-0.1"),
        ({"p_straight": 1.5}, r"p_straight=1.5.*\[0, 1\]"),
    ],
)
def test_bad_balance_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        data.BalanceConfig(**kwargs)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"episodes_per_map": 0}, r"episodes_per_map=0.*positive"),
        ({"maps": ("track", "nowhere")}, r"maps='nowhere'.*allowed"),
        ({"image_size": 31}, r"image_size=31"),
    ],
)
def test_bad_collection_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        data.CollectConfig(**kwargs)


def test_heldout_map_must_be_collected():
    with pytest.raises(ValueError, match=r"heldout_map='oval'"):
        data.check_heldout(["track", "large"], "oval")


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_same_seed_same_bytes_other_seed_other_data(tmp_path, tiny_collect):
    from dataclasses import replace

    for name, cfg in (("a", tiny_collect), ("b", tiny_collect), ("c", replace(tiny_collect, seed=1))):
        data.save(data.collect(cfg, progress=False), tmp_path / name, cfg)
    assert _digest(tmp_path / "a" / data.DEMOS) == _digest(tmp_path / "b" / data.DEMOS)
    assert _digest(tmp_path / "a" / data.SAMPLES) == _digest(tmp_path / "b" / data.SAMPLES)
    assert _digest(tmp_path / "a" / data.DEMOS) != _digest(tmp_path / "c" / data.DEMOS)


def test_workers_do_not_change_the_data(tiny_collect):
    from dataclasses import replace

    one = data.collect(tiny_collect, progress=False)
    two = data.collect(replace(tiny_collect, workers=2), progress=False)
    assert np.array_equal(one.images, two.images) and np.array_equal(one.steering, two.steering)


def test_saved_dataset_round_trips_and_is_reused(tmp_path, tiny_collect):
    demos = data.collect_or_load(tiny_collect, tmp_path, progress=False)
    man = artifacts.read_json(tmp_path / data.DEMOS_MANIFEST)
    assert man["params"]["maps"] == ["track", "oval"] and man["samples"] == len(demos)
    assert {"torch", "highway-env", "gymnasium"} <= set(man["packages"]) and man["git_commit"]
    again = data.collect_or_load(tiny_collect, tmp_path, progress=False)
    assert again.manifest["created"] == man["created"]  # reused, not re-collected
    assert np.array_equal(again.images, demos.images) and again.images.dtype == np.uint8
    assert again.images.shape[1:] == (3, 64, 64)
    assert set(demos.samples.columns) >= {"map", "episode", "step", "speed", "throttle", "steering"}
    assert np.all(np.abs(again.steering) <= 1.0)


def test_missing_dataset_names_the_notebook(tmp_path):
    with pytest.raises(FileNotFoundError, match="01_data"):
        data.load(tmp_path / "nothing")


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
