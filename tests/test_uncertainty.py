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


@pytest.mark.parametrize("dtype", ["float32", "bfloat16"])
def test_fast_mc_without_dropout_is_the_network(net, dtype):
    """Folding, the shared prefix and the layout change only rounding: at p = 0 every pass is the network
    (float32: its output to 1e-5; bfloat16: its pooled features to bf16's rounding, 8 bits)."""
    torch.manual_seed(5)
    x = torch.rand(3, 3, 32, 32)
    fast = uncertainty.FastMC(net, 0.0, 4, dtype)
    s = fast.samples(x)
    with torch.no_grad():
        det = net.eval()(x)[:, 0]
        ref = torch.flatten(torch.nn.functional.adaptive_avg_pool2d(net.body(net.stem(x)), 1), 1)
        h = fast.first(fast.stem(x.to(fast.dtype).contiguous(memory_format=torch.channels_last)))
        feats = fast._passes(h, [torch.ones(1, dtype=fast.dtype)] * 8, 1.0)
    assert s.dtype == torch.float32 and s.shape == (4, 3) and torch.equal(s[0], s[1])
    assert float((feats - ref).norm() / ref.norm()) < (1e-5 if dtype == "float32" else 0.02)
    if dtype == "float32":
        assert torch.allclose(s, det.expand(4, 3), atol=1e-5)


@pytest.mark.parametrize("dtype", ["float32", "bfloat16"])
def test_fast_mc_estimates_the_same_distribution_as_mc_dropout(net, dtype):
    """Other masks and numerics, the same estimator: over many draws the MC means and variances agree
    (tolerances as in the batched-vs-loop test above; bf16 rounding adds < 1% here)."""
    x = torch.rand(6, 3, 32, 32)
    cfg = MCConfig(0.3, 10)
    torch.manual_seed(1)
    ref = [uncertainty.mc_predict(net, x, cfg) for _ in range(100)]
    fast = uncertainty.FastMC(net, cfg.p, cfg.N, dtype)
    torch.manual_seed(2)
    new = [fast.predict(x) for _ in range(100)]
    rm, rv = (np.stack([r[i] for r in ref]) for i in (0, 1))
    fm, fv = (np.stack([r[i] for r in new]) for i in (0, 1))
    tol = 5 * np.sqrt(2 * rv.mean(0) / cfg.N / 100) + (0.01 * np.abs(rm.mean(0)) if dtype == "bfloat16" else 0)
    assert np.all(np.abs(fm.mean(0) - rm.mean(0)) < tol)
    assert np.allclose(fv.mean(0), rv.mean(0), rtol=0.25) and np.all(fv.mean(0) > 0)


def test_fast_mc_masks_follow_torchs_stream(net):
    """Seeded by torch's generator: the same seed gives the same draws, another seed others; and one
    call takes exactly one number from the stream (so a private stream governs it as it does mc_dropout)."""
    x = torch.rand(2, 3, 32, 32)
    fast = uncertainty.FastMC(net, 0.3, 6, "float32")
    torch.manual_seed(7)
    a = fast.samples(x)
    after = torch.rand(1)
    torch.manual_seed(7)
    b = fast.samples(x)
    assert torch.equal(a, b) and torch.equal(torch.rand(1), after)
    torch.manual_seed(8)
    assert not torch.equal(fast.samples(x), a)


def test_fast_mc_masks_drop_at_p_rounded_to_16_bits_and_rescale_by_it(net):
    fast = uncertainty.FastMC(net, 0.3, 4, "float32")
    assert fast.p_eff == round(0.3 * 65536) / 65536 and abs(fast.p_eff - 0.3) < 8e-6
    keep = fast._keep(np.random.default_rng(0), (400, 8, 5, 5))  # NCHW view of an NHWC draw
    assert keep.dtype == torch.bool and keep.shape == (400, 8, 5, 5) and keep.permute(0, 2, 3, 1).is_contiguous()
    rate = keep.float().mean().item()  # 80,000 decisions: sd 0.0016
    assert abs(rate - (1 - fast.p_eff)) < 0.006
    assert uncertainty.FastMC(net, 0.9999999, 4, "float32").p_eff < 1  # never a mask that drops everything


def test_compiled_fast_mc_is_the_eager_one_up_to_rounding(net):
    """``compile``: the same masks (torch's stream as before) through the compiled passes: equal up to rounding."""
    x = torch.rand(2, 3, 32, 32)
    eager, compiled = uncertainty.FastMC(net, 0.3, 4, "float32"), uncertainty.FastMC(net, 0.3, 4, "float32", compile=True)
    torch.manual_seed(3)
    a = eager.samples(x)
    torch.manual_seed(3)
    b = compiled.samples(x)
    assert torch.allclose(a, b, rtol=1e-4, atol=1e-5) and a.std() > 0


def test_compile_inference_gives_every_caller_its_own_code_object():
    """Compiled entries live on a code object: one per caller, so networks of earlier runs of a process never
    push a later one past dynamo's recompile limit (and past it, dynamo raises rather than running eager)."""
    import torch._dynamo.config as dynamo

    from uarl.imitation.model import compile_inference

    def f(x):
        return x + 1

    a, b = compile_inference(f, backend="eager"), compile_inference(f, backend="eager")
    code = [g.compiled._torchdynamo_orig_callable.__code__ for g in (a, b)]
    assert code[0] is not code[1] and code[0] is not f.__code__ and dynamo.fail_on_recompile_limit_hit
    assert torch.equal(a(torch.ones(2)), torch.full((2,), 2.0))


def test_compile_inference_compiles_with_frozen_weights(monkeypatch):
    """Every call of the compiled function runs under inductor's ``freezing`` (so its compilation does), and
    leaves the global setting as it was."""
    import torch._inductor.config as inductor

    from uarl.imitation.model import compile_inference

    seen = []

    def backend(gm, inputs):
        seen.append(inductor.freezing)
        return gm.forward

    f = compile_inference(lambda x: x * 2, backend=backend)
    assert torch.equal(f(torch.ones(3)), torch.full((3,), 2.0)) and seen == [True] and not inductor.freezing


@pytest.mark.parametrize("kwargs, match", [({"p": 1.0}, "p=1.0"), ({"N": 1}, "N=1"), ({"dtype": "float16"}, "dtype='float16'.*allowed")])
def test_fast_mc_bad_parameters(net, kwargs, match):
    with pytest.raises(ValueError, match=match):
        uncertainty.FastMC(net, **{"p": 0.3, "N": 5, "dtype": "float32", **kwargs})
