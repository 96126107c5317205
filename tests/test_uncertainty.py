import numpy as np
import pytest
import torch

from uarl.imitation import uncertainty
from uarl.imitation.model import ResNet18Dropout, mc_dropout
from uarl.imitation.uncertainty import MCConfig


@pytest.fixture(scope="module")
def net():
    torch.manual_seed(0)
    m = ResNet18Dropout(0.3, width=8, image_size=32)
    # a few training steps so that BatchNorm statistics and weights are not at their init
    opt = torch.optim.SGD(m.parameters(), lr=0.05)
    x, y = torch.rand(32, 3, 32, 32), torch.rand(32, 1) - 0.5
    for _ in range(5):
        loss = torch.nn.functional.mse_loss(m(x), y)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return m.eval()


def test_architecture_is_resnet18_with_dropout_after_each_block():
    from uarl.imitation.model import BasicBlock, MCDropout

    m = ResNet18Dropout(0.2)
    body = list(m.body)
    assert [type(b).__name__ for b in body] == ["BasicBlock", "MCDropout"] * 8
    assert sum(isinstance(b, BasicBlock) for b in m.modules()) == 8
    assert sum(isinstance(b, MCDropout) for b in m.modules()) == 9  # 8 blocks + head
    assert [blk.conv1.out_channels for blk in body[::2]] == [64, 64, 128, 128, 256, 256, 512, 512]
    assert m(torch.rand(2, 3, 64, 64)).shape == (2, 1)
    assert m.set_dropout(0.4).dropout == 0.4


def test_mc_mode_keeps_batchnorm_in_inference_and_dropout_active(net):
    x = torch.rand(4, 3, 32, 32)
    with torch.no_grad():
        net.eval()
        a, b = net(x), net(x)
        assert torch.equal(a, b)  # eval: deterministic
        with mc_dropout(net):
            assert not net.training
            c, d = net(x), net(x)
        assert not torch.equal(c, d)  # MC: stochastic
    bn = next(m for m in net.modules() if isinstance(m, torch.nn.BatchNorm2d))
    before = bn.running_mean.clone()
    uncertainty.mc_predict(net, x, MCConfig(0.3, 5))
    assert torch.equal(before, bn.running_mean)  # MC sampling does not update BN statistics


def test_batched_estimator_matches_the_plain_loop_in_distribution(net):
    """Over many independent draws, means and variances of both estimators agree."""
    x = torch.rand(6, 3, 32, 32)
    cfg = MCConfig(0.3, 10)
    torch.manual_seed(1)
    batched = [uncertainty.mc_predict(net, x, cfg) for _ in range(100)]
    torch.manual_seed(2)
    loop = [uncertainty.mc_predict_loop(net, x, cfg) for _ in range(100)]
    bm, bv = (np.stack([r[i] for r in batched]) for i in (0, 1))
    lm, lv = (np.stack([r[i] for r in loop]) for i in (0, 1))
    # the MC mean of N samples fluctuates with sd sqrt(var / N); over 100 draws the average
    # of the means has sd sqrt(var / N / 200); allow 5 of those (two independent averages)
    tol = 5 * np.sqrt(2 * lv.mean(0) / cfg.N / 100)
    assert np.all(np.abs(bm.mean(0) - lm.mean(0)) < tol)
    # expected variance agrees within 25%: the sample variance of N = 10 has a relative sd of
    # about sqrt(2 / 9) = 0.47; averaged over 100 draws 0.047, so 0.25 is > 3.5 sd of the difference
    assert np.allclose(bv.mean(0), lv.mean(0), rtol=0.25)
    assert np.all(bv.mean(0) > 0)


def test_zero_dropout_gives_zero_variance_and_the_deterministic_output(net):
    x = torch.rand(3, 3, 32, 32)
    mean, var = uncertainty.mc_predict(net, x, MCConfig(0.0, 5))
    assert np.all(var == 0)
    with torch.no_grad():
        det = net.eval()(x)[:, 0].numpy()
    assert np.allclose(mean, det, atol=1e-5)
    from uarl.imitation.model import dropout_rate

    with dropout_rate(net, 0.0):
        samples = uncertainty.mc_samples(net, x, 5).numpy()  # the batched path itself: equal to rounding
    assert np.all(samples.var(axis=0, ddof=1) < 1e-10)


def test_variance_is_unbiased_correction_one(net):
    torch.manual_seed(3)
    x = torch.rand(2, 3, 32, 32)
    torch.manual_seed(4)
    samples = uncertainty.mc_samples(net.set_dropout(0.3), x, 7).numpy()
    torch.manual_seed(4)
    _, var = uncertainty.mc_predict(net, x, MCConfig(0.3, 7))
    assert np.allclose(var, samples.var(axis=0, ddof=1), rtol=1e-4)


def test_gaussian_nll_matches_torch():
    rng = np.random.default_rng(0)
    y, m = rng.normal(size=100), rng.normal(size=100)
    v = rng.uniform(0, 0.5, size=100)
    v[:3] = 0.0  # floored
    ours = uncertainty.nll_gaussian(y, m, v).mean()
    ref = torch.nn.GaussianNLLLoss(full=True, eps=uncertainty.VARIANCE_FLOOR)(torch.tensor(m), torch.tensor(y), torch.tensor(v))
    assert np.isclose(ours, float(ref), rtol=1e-6)


def test_paper_nll_is_the_printed_formula():
    y, m, v = np.array([0.5]), np.array([0.1]), np.array([0.04])
    assert np.isclose(uncertainty.nll_paper(y, m, v)[0], -0.5 * np.log(0.04) + 0.16 / 0.08)


@pytest.mark.parametrize("p, N, match", [(1.0, 10, r"p=1.0.*\[0, 1\)"), (-0.1, 10, r"p=-0.1"), (0.3, 1, r"N=1.*N >= 2")])
def test_bad_mc_config(p, N, match):
    with pytest.raises(ValueError, match=match):
        MCConfig(p, N)


def test_mc_predict_restores_the_callers_dropout_rate_and_mode(net):
    x = torch.rand(3, 3, 32, 32)
    for cfg in (MCConfig(0.0, 5), MCConfig(0.4, 5)):
        for train in (True, False):
            net.set_dropout(0.3).train(train)
            uncertainty.mc_predict(net, x, cfg)
            assert net.dropout == 0.3 and net.training == train, (cfg, train)
            uncertainty.mc_predict_loop(net, x, cfg)
            assert net.dropout == 0.3 and net.training == train, (cfg, train)
    net.eval()


def test_last_stage_estimator_has_a_deterministic_prefix(net):
    x = torch.rand(4, 3, 32, 32)
    with torch.no_grad(), mc_dropout(net):
        assert torch.equal(net.features_prefix(x), net.features_prefix(x))  # no dropout before the last stage
    torch.manual_seed(0)
    mean, var = uncertainty.mc_predict(net, x, MCConfig(0.3, 20), last_stage_only=True)
    torch.manual_seed(0)
    _, var_full = uncertainty.mc_predict(net, x, MCConfig(0.3, 20))
    assert mean.shape == var.shape == (4,) and np.all(var > 0)
    assert not np.allclose(var, var_full)  # another estimator, not assumed equivalent
    with torch.no_grad():
        net.eval()
        assert torch.allclose(net.from_prefix(net.features_prefix(x)), net(x), atol=1e-5)
