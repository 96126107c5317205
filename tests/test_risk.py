import numpy as np
import pytest
from helpers import tiny_il

from uarl.risk import estimators as risk
from uarl.config import RiskSpec


@pytest.fixture(scope="module")
def ctx(tmp_path_factory):
    d = tiny_il(tmp_path_factory.mktemp("il"))
    return risk.RiskContext(il_dir=d, calibration_dir=d / "calibration", seed=0, device="cpu")


@pytest.fixture(scope="module")
def images():
    return (np.random.default_rng(1).random((5, 3, 64, 64)) * 255).astype(np.uint8)


INFOS = [{"ttc": t, "gap": 5.0} for t in (np.inf, 4.0, 1.0, 0.5, 0.1)]


@pytest.mark.parametrize("name, params", [("mc_dropout", {"N": 6}), ("mc_dropout_last", {"N": 6}), ("mc_dropout_fast", {"N": 6}), ("ensemble", {"K": 2}),
                                          ("constant", {}), ("shuffled", {}), ("untrained", {}), ("oracle", {})])
def test_every_estimator_gives_a_finite_nonnegative_g_per_state(ctx, images, name, params):
    out = risk.build(name, RiskSpec(estimator=name, params=params).params, ctx)(images, INFOS)
    assert out.g.shape == out.signal.shape == (5,)
    assert np.all(np.isfinite(out.g)) and np.all(out.g >= 0)


@pytest.mark.parametrize("name, params", [("mc_dropout", {"N": 6}), ("mc_dropout_last", {"N": 6}), ("mc_dropout_fast", {"N": 6}),
                                          ("ensemble", {"K": 2}), ("constant", {}), ("untrained", {}), ("oracle", {})])
def test_stochastic_says_whether_the_signal_is_a_draw_from_torchs_stream(ctx, images, name, params):
    """04 draws a signal again (``risk_study.signal_draws``) exactly where ``stochastic`` says it is torch's draw:
    the same seed gives the same signal, another seed another one; a deterministic estimator ignores the seed.
    (``shuffled`` draws from a generator of its own, seeded by the context: neither.)"""
    import torch

    est = risk.build(name, RiskSpec(estimator=name, params=params).params, ctx)

    def at(seed):
        torch.manual_seed(seed)
        return est(images, INFOS).signal

    assert np.array_equal(at(3), at(3))
    assert (not np.array_equal(at(3), at(4))) == est.stochastic


def test_placebos_are_calibrated_on_mc_dropout(ctx, images):
    cal = ctx.calibration()
    const = risk.build("constant", {}, ctx)(images, INFOS).g
    assert np.allclose(const, cal["mean_g"]) and cal["mean_g"] == pytest.approx(cal["bank"].mean(), rel=1e-5)
    shuffled = risk.build("shuffled", {}, ctx)(np.repeat(images, 40, axis=0), INFOS * 40).g
    assert set(np.round(shuffled, 6)) <= set(np.round(cal["bank"].astype(float), 6))  # drawn from the bank
    again = risk.build("shuffled", {}, ctx)(np.repeat(images, 40, axis=0), INFOS * 40).g
    assert np.array_equal(shuffled, again)  # seeded
    assert cal["untrained_scale"] > 0 and np.isfinite(cal["untrained_scale"])


def test_the_calibration_uses_the_forward_it_names_and_keeps_the_papers_content(ctx):
    """``calibration.estimator``: ``mc_dropout`` (every committed profile) writes exactly the info every committed run
    read; ``mc_dropout_fast`` (the default) computes the bank with ``FastMC``'s forward (other numerics: other g, of
    the same size) and says so."""
    import torch

    from uarl.imitation.train import load_member

    model = load_member(ctx.il_dir, 0)[0]
    imgs = (np.random.default_rng(2).random((40, 3, 64, 64)) * 255).astype(np.uint8)
    torch.manual_seed(0)
    paper, bank_p = risk.calibrate(model, imgs, 0.3, 6, untrained_seed=1)
    torch.manual_seed(0)
    fast, bank_f = risk.calibrate(model, imgs, 0.3, 6, untrained_seed=1, estimator="mc_dropout_fast")
    assert set(paper) == {"p", "N", "n_states", "mean_g", "sd_g", "architecture", "untrained_seed", "untrained_mean_g_raw",
                          "untrained_scale"}
    assert set(fast) == set(paper) | {"estimator"} and fast["estimator"] == "mc_dropout_fast"
    assert bank_p.shape == bank_f.shape == (40,) and not np.array_equal(bank_p, bank_f)
    assert fast["mean_g"] == pytest.approx(paper["mean_g"], rel=0.5) and fast["untrained_scale"] > 0
    torch.manual_seed(0)
    assert np.array_equal(risk.calibrate(model, imgs, 0.3, 6, untrained_seed=1, estimator="mc_dropout_fast")[1], bank_f)
    # the fast forward in float32 (calibration.dtype on a machine without bf16 units) is another bank, and says so
    f32, bank_32 = risk.calibrate(model, imgs, 0.3, 6, untrained_seed=1, estimator="mc_dropout_fast", dtype="float32")
    assert set(f32) == set(fast) | {"dtype"} and f32["dtype"] == "float32" and not np.array_equal(bank_32, bank_f)
    assert f32["mean_g"] == pytest.approx(fast["mean_g"], rel=0.05)
    with pytest.raises(ValueError, match=r"calibration.estimator='ensemble': allowed \['mc_dropout', 'mc_dropout_fast'\]"):
        risk.calibrate(model, imgs, 0.3, 6, untrained_seed=1, estimator="ensemble")


def test_untrained_network_is_the_same_for_the_same_seed_and_not_the_il_network(ctx):
    import torch

    arch = ctx.calibration()["architecture"]
    a, b = risk.untrained_network(arch, 5, "cpu"), risk.untrained_network(arch, 5, "cpu")
    assert all(torch.equal(p, q) for p, q in zip(a.state_dict().values(), b.state_dict().values()))
    from uarl.imitation.train import load_member

    il = load_member(ctx.il_dir, 0)[0]
    assert not all(torch.equal(p, q) for p, q in zip(a.state_dict().values(), il.state_dict().values()))


def test_oracle_rises_as_the_time_to_collision_falls(ctx, images):
    g = risk.build("oracle", {"ttc_scale": 1.0}, ctx)(images, INFOS).g
    assert g[0] == 0.0 and np.all(np.diff(g) > 0) and g[-1] < 1.0


def test_ensemble_variance_is_zero_for_identical_members(tmp_path, images):
    import shutil

    from uarl.imitation import train as imitation

    d = tiny_il(tmp_path, members=1)
    shutil.copy(d / imitation.member_file(0), d / imitation.member_file(1))
    out = risk.build("ensemble", {"K": 2}, risk.RiskContext(il_dir=d))(images, INFOS)
    assert np.allclose(out.signal, 0, atol=1e-10)


def test_nonfinite_variance_is_refused():
    with pytest.raises(ValueError, match="non-finite variance"):
        risk.g_of_variance(np.array([0.1, np.nan]))


def test_estimator_needing_an_artifact_says_which(images):
    with pytest.raises(ValueError, match="needs the IL networks"):
        risk.build("mc_dropout", {}, risk.RiskContext())
    with pytest.raises(ValueError, match="needs the risk calibration"):
        risk.build("constant", {}, risk.RiskContext())(images, INFOS)


def test_doses_set_on_policy_constant_g_and_oracle_gain(ctx, images):
    """The second edition's dose options: a constant's g given directly, an oracle's gain; at their
    neutral values the estimators' identities are the first study's."""
    from uarl.behaviour import identity

    assert np.allclose(risk.build("constant", {"g": 0.0861}, ctx)(images, INFOS).g, 0.0861)
    base = risk.build("oracle", {}, ctx)(images, INFOS).g
    np.testing.assert_allclose(risk.build("oracle", {"gain": 3.0}, ctx)(images, INFOS).g, 3.0 * base)
    assert identity(RiskSpec(estimator="constant", params={})) == identity(RiskSpec(estimator="constant", params={"g": None}))
    assert identity(RiskSpec(estimator="oracle", params={"gain": 1.0})) == identity(RiskSpec(estimator="oracle", params={}))
    assert identity(RiskSpec(estimator="oracle", params={"gain": 2.0}))["params"] == {"ttc_scale": 1.0, "gain": 2.0}
    with pytest.raises(ValueError, match="g"):
        RiskSpec(estimator="constant", params={"g": -1.0})


def test_a_constant_with_its_own_g_reads_no_calibration():
    from uarl import config, pipeline

    given = config.Condition(name="c", l_risk=0.02, risk=RiskSpec(estimator="constant", params={"g": 0.08}))
    calibrated = config.Condition(name="c", l_risk=0.02, risk=RiskSpec(estimator="constant"))
    assert pipeline.input_names(given, "cnn") == () and pipeline.input_names(calibrated, "cnn") == ("calibration",)
    out = risk.build("constant", {"g": 0.08}, risk.RiskContext())(np.zeros((2, 3, 64, 64), np.uint8), [{}, {}])
    assert np.allclose(out.g, 0.08)


@pytest.fixture(scope="module")
def density_ctx(tmp_path_factory):
    """A tiny IL artifact with a training split, and a dataset of smooth gray scenes (the 'demonstrations')."""
    from uarl import artifacts
    from uarl.imitation.train import SPLITS
    from uarl.scenario import data

    root = tmp_path_factory.mktemp("density")
    il = tiny_il(root / "il", members=1)
    rng = np.random.default_rng(3)
    base = rng.uniform(90, 160, size=(300, 3, 1, 1))
    images = np.clip(base + rng.normal(0, 8, size=(300, 3, 64, 64)), 0, 255).astype(np.uint8)
    (root / "data").mkdir()
    artifacts.save_npz(root / "data" / data.DEMOS, images=images, steering=np.zeros(300, np.float32))
    artifacts.save_npz(il / SPLITS, train=np.arange(250), val=np.arange(250, 300), eval=np.arange(0))
    ctx = risk.RiskContext(il_dir=il, dataset_dir=root / "data", seed=0, device="cpu")
    return ctx, images


def test_mahalanobis_is_larger_off_the_demonstrations_and_deterministic(density_ctx):
    ctx, images = density_ctx
    est = risk.build("mahalanobis", {"max_states": 200}, ctx)
    held_in = est(images[250:], [{}] * 50)
    noise = (np.random.default_rng(4).random((50, 3, 64, 64)) * 255).astype(np.uint8)
    off = est(noise, [{}] * 50)
    assert np.median(off.signal) > 5 * np.median(held_in.signal)  # far from the training states' features
    assert np.all(held_in.g >= 0) and np.all(off.g <= 1.0) and np.all(np.isfinite(off.g))
    assert np.array_equal(est(images[250:], [{}] * 50).signal, held_in.signal)  # one deterministic pass
    # the fit reads the IL training split only: the same states give the same fit
    again = risk.build("mahalanobis", {"max_states": 200}, ctx)
    assert np.allclose(again.precision, est.precision) and np.allclose(again.mean, est.mean)
    sub = risk.build("mahalanobis", {"max_states": 100}, ctx)  # other states drawn: another fit
    assert not np.allclose(sub.mean, est.mean)


def test_mahalanobis_needs_the_dataset_and_is_not_an_rl_condition(density_ctx):
    from uarl.config import Condition

    ctx, _ = density_ctx
    with pytest.raises(ValueError, match="needs the IL networks .* and their dataset"):
        risk.build("mahalanobis", {}, risk.RiskContext(il_dir=ctx.il_dir))
    with pytest.raises(ValueError, match=r"condition 'm': estimator 'mahalanobis' is a risk-study signal .*allowed: \["):
        Condition(name="m", l_risk=0.02, risk={"estimator": "mahalanobis"})
