import numpy as np
import pandas as pd
import pytest
import torch

from uarl.imitation import train as imitation


def _samples():
    rows = [(m, e, s) for m in ("track", "oval", "large") for e in range(5) for s in range(10)]
    return pd.DataFrame(rows, columns=["map", "episode", "step"])


def test_split_is_by_episode_and_holds_out_the_map():
    s = _samples()
    kept = np.arange(len(s))
    sp = imitation.split_by_episode(s, kept, "large", 0.2, seed=0)
    assert set(s.iloc[sp["eval"]]["map"]) == {"large"} and len(sp["eval"]) == 50
    train_eps = set(map(tuple, s.iloc[sp["train"]][["map", "episode"]].to_numpy().tolist()))
    val_eps = set(map(tuple, s.iloc[sp["val"]][["map", "episode"]].to_numpy().tolist()))
    assert train_eps and val_eps and not (train_eps & val_eps)
    assert "large" not in {m for m, _ in train_eps | val_eps}
    assert len(sp["train"]) + len(sp["val"]) + len(sp["eval"]) == len(s)


def test_split_without_the_heldout_map_fails():
    with pytest.raises(ValueError, match=r"heldout_map='town5'.*no such map"):
        imitation.split_by_episode(_samples(), np.arange(150), "town5", 0.2, 0)


def test_random_flip_mirrors_images_and_negates_steering():
    x = torch.zeros(64, 3, 8, 8)
    x[..., 0] = 1.0
    y = torch.linspace(-1, 1, 64)[:, None]
    xf, yf = imitation.random_flip(x, y, torch.Generator().manual_seed(0))
    flipped = yf[:, 0] != y[:, 0]
    assert 10 < int(flipped.sum()) < 54
    assert torch.all(xf[flipped][..., -1] == 1.0) and torch.all(xf[~flipped][..., 0] == 1.0)
    assert torch.allclose(yf[flipped], -y[flipped])


def test_training_learns_and_checkpoint_round_trips(tmp_path):
    """A tiny network learns a steering signal that is visible in the image."""
    from uarl.config import ILConfig

    rng = np.random.default_rng(0)
    n = 256
    steer = rng.uniform(-0.8, 0.8, n).astype(np.float32)
    images = np.zeros((n, 3, 32, 32), np.uint8)
    cols = ((steer + 1) / 2 * 31).astype(int)
    images[np.arange(n), :, :, cols] = 255  # a bright column whose position encodes steering
    s = pd.DataFrame({"map": ["track"] * 128 + ["large"] * 128, "episode": np.arange(n) // 16, "step": np.arange(n) % 16})
    splits = imitation.split_by_episode(s, np.arange(n), "large", 0.25, 0)
    cfg = ILConfig(width=8, max_epochs=12, patience=12, batch_size=32, lr=3e-3, flip=True, dropout=0.1)
    model, history, best = imitation.train(cfg, 0, images, steer, splits, tmp_path, member=1, progress=False)
    assert history["train_loss"].iloc[-1] < 0.5 * history["train_loss"].iloc[0]
    loaded, payload = imitation.load_member(tmp_path, 1, image_size=32, in_channels=3)
    assert payload["epoch"] == best["best_epoch"] and payload["seed"] == 0
    idx = splits["val"]
    assert np.allclose(imitation.predict(loaded, images, idx), imitation.predict(model, images, idx), atol=1e-5)
    with pytest.raises(ValueError, match="trained on 32px images, but image_size=64"):
        imitation.load_member(tmp_path, 1, image_size=64)
    with pytest.raises(FileNotFoundError, match="ensemble_size to >= 3"):
        imitation.load_member(tmp_path, 2)


def test_predict_keeps_the_callers_order_and_mode():
    from uarl.imitation.model import ResNet18Dropout

    torch.manual_seed(0)
    model = ResNet18Dropout(0.3, width=8, image_size=32)
    images = (np.random.default_rng(0).random((10, 3, 32, 32)) * 255).astype(np.uint8)
    idx = np.array([7, 2, 9, 0, 5])
    model.train()
    out = imitation.predict(model, images, idx, batch_size=2)
    assert model.training  # the caller's mode is back
    single = np.array([imitation.predict(model, images, np.array([i]))[0] for i in idx])
    assert np.allclose(out, single, atol=1e-5)


def test_missing_checkpoint_names_the_notebook(tmp_path):
    with pytest.raises(FileNotFoundError, match="02_imitation"):
        imitation.load_checkpoint(tmp_path / "none.pt")


def test_bad_il_config():
    from pydantic import ValidationError

    from uarl.config import ILConfig

    with pytest.raises(ValidationError, match=r"dropout"):
        ILConfig(dropout=1.2)
    with pytest.raises(ValidationError, match=r"val_fraction"):
        ILConfig(val_fraction=0)
