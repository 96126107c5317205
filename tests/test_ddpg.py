"""The two stabilisers of uarl.rl.ddpg on a small continuous-control task (gymnasium's Pendulum)."""

import numpy as np
import torch

from uarl.rl.ddpg import DDPG


def _params(module):
    return [p.detach().clone() for p in module.parameters()]


def _same(a, b):
    return all(torch.equal(x, y) for x, y in zip(a, b))


def _model(**kw):
    return DDPG("MlpPolicy", "Pendulum-v1", learning_starts=50, batch_size=32, seed=0, device="cpu",
                policy_kwargs={"net_arch": [32]}, **kw)


def test_actor_warmup_trains_only_the_critic_first(tmp_path, monkeypatch):
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # where stable-baselines3's default logger would write
    torch.set_num_threads(1)
    model = _model(actor_warmup=60)
    actor0, critic0 = _params(model.actor), _params(model.critic)
    model.learn(100)  # 50 updates <= 60: the actor is untouched, the critic is not
    assert model._n_updates == 50
    assert _same(_params(model.actor), actor0) and _same(_params(model.actor_target), actor0)
    assert not _same(_params(model.critic), critic0)
    model.learn(30, reset_num_timesteps=False)  # updates 51..80: the actor learns from update 61 on
    assert not _same(_params(model.actor), actor0)
    assert not list(tmp_path.glob("SB3-*"))  # DDPG built directly logs nowhere either


def test_preact_l2_keeps_the_actor_out_of_the_tanh_tails():
    torch.set_num_threads(1)
    pre = {}
    for l2 in (0.0, 10.0):
        model = _model(preact_l2=l2, learning_rate=3e-3)
        model.learn(400)
        obs = torch.as_tensor(model.replay_buffer.observations[:400, 0])
        with torch.no_grad():
            pre[l2] = float(model._actor_output(obs)[1].abs().mean())
    assert pre[10.0] < 0.5 * pre[0.0]


def test_saves_and_loads_its_settings(tmp_path):
    model = _model(actor_warmup=7, preact_l2=0.5)
    model.save(tmp_path / "m.zip")
    back = DDPG.load(tmp_path / "m.zip", device="cpu")
    assert (back.actor_warmup, back.preact_l2) == (7, 0.5)
    obs = np.zeros((1, 3), np.float32)
    assert np.allclose(back.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
