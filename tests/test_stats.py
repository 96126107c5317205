"""The second edition's statistics (uarl.analysis.stats) against known values."""

import math

import numpy as np
import pytest
from scipy import stats as sps

from uarl.analysis import stats


def test_the_t_interval_is_scipys_and_the_effect_is_a_relative_change():
    rng = np.random.default_rng(0)
    c = rng.uniform(4, 6, 12)
    t = c * np.exp(rng.normal(math.log(0.8), 0.05, 12))  # a 20% reduction
    e = stats.paired_effect(t, c, n_boot=2000)
    x = np.log(t / c)
    lo, hi = sps.t.interval(0.95, len(x) - 1, loc=x.mean(), scale=sps.sem(x))
    assert e["t"] == pytest.approx((math.expm1(lo), math.expm1(hi)))
    assert e["change"] == pytest.approx(-0.2, abs=0.03) and e["excludes_zero"]
    assert e["conservative"][0] <= min(e["t"][0], e["bca"][0]) + 1e-12
    assert e["conservative"][1] >= max(e["t"][1], e["bca"][1]) - 1e-12
    null = stats.paired_effect(c * np.exp(rng.normal(0, 0.05, 12)), c, n_boot=2000)
    assert not null["excludes_zero"] or null["p_t"] < 0.05


def test_tost_declares_equivalence_only_inside_the_margin():
    rng = np.random.default_rng(1)
    tight = rng.normal(0.0, 0.02, 40)
    assert stats.tost(tight, 0.0764)["equivalent"]
    shifted = rng.normal(math.log(0.92), 0.02, 40)  # -8%: beyond a 7.64% margin
    assert not stats.tost(shifted, 0.0764)["equivalent"]
    with pytest.raises(ValueError, match="margin=1.5"):
        stats.tost(tight, 1.5)


def test_holm_step_down():
    out = stats.holm({"a": 0.01, "b": 0.04, "c": 0.03})
    assert [round(out[k]["p_holm"], 6) for k in "abc"] == [0.03, 0.06, 0.06]
    assert [out[k]["reject"] for k in "abc"] == [True, False, False]


def test_power_and_seeds_needed():
    # the textbook paired t-test: effect 0.5 sd at 80% power needs 34 pairs
    assert stats.seeds_for(stats.power_paired_t, effect=0.5, sd=1.0) == 34
    assert stats.power_paired_t(34, 0.5, 1.0) >= 0.8 > stats.power_paired_t(33, 0.5, 1.0)
    n_tost = stats.seeds_for(stats.power_tost, margin=0.0764, sd=0.15)
    assert n_tost is not None and stats.power_tost(n_tost, 0.0764, 0.15) >= 0.8
    assert stats.power_tost(n_tost - 1, 0.0764, 0.15) < 0.8


def test_bad_pairs_fail_naming_the_problem():
    with pytest.raises(ValueError, match="at least 3 pairs"):
        stats.paired_effect([1, 2], [1, 2])
    with pytest.raises(ValueError, match="finite and > 0"):
        stats.paired_effect([1, 2, 0], [1, 2, 3])
