import pytest
import numpy as np
import pandas as pd

from uarl.procedures import risk_study as riskstudy


def _rows():
    # 4 episodes: two end in a collision after 10 steps, one leaves the road, one times out
    rows = []
    for e, (end, n) in enumerate([("collision", 10), ("collision", 12), ("off_road", 8), ("time", 15)]):
        for t in range(n):
            rows.append({"episode_id": e, "t": t, "termination": end, "steps_to_end": n - t, "speed": 5.0 + t,
                         "gap": 50.0 - 4 * t if end == "collision" else np.inf, "ttc": np.inf, "lateral_offset": 0.1 * t, "map": "track"})
    return pd.DataFrame(rows)


def test_labels_mark_the_last_k_acting_states_and_never_the_crash_frame():
    rows = riskstudy.add_labels(_rows(), [3])
    ep0 = rows[rows["episode_id"] == 0]
    assert ep0["collision_3"].tolist() == [0] * 7 + [1, 1, 1]  # t = 7, 8, 9 (the crash follows t = 9's action)
    assert rows[rows["episode_id"] == 2]["collision_3"].sum() == 0 and rows[rows["episode_id"] == 2]["off_road_3"].sum() == 3
    assert rows[rows["episode_id"] == 3][["collision_3", "off_road_3"]].to_numpy().sum() == 0


def test_auroc_table_scores_a_perfect_and_a_useless_signal():
    rows = riskstudy.add_labels(_rows(), [3])
    perfect = rows["collision_3"].to_numpy() * 1.0 + 0.01 * np.random.default_rng(0).random(len(rows))
    useless = np.random.default_rng(1).random(len(rows))
    score = riskstudy.scores(rows, {"perfect": perfect, "useless": useless})
    t = riskstudy.auroc_table(rows, score, [3], n_boot=50, seed=0, cost={"perfect": 1.5},
                              subsets={"all": np.ones(len(rows), bool)})
    col = t[t["outcome"] == "collision"].set_index("signal")
    assert col.loc["perfect", "auroc"] == 1.0 and col.loc["perfect", "ms_per_state"] == 1.5
    assert 0.2 < col.loc["useless", "auroc"] < 0.8
    assert col.loc["gap", "auroc"] > 0.8  # the gap closes before these collisions
    assert col.loc["perfect", "positives"] == 6 and col.loc["perfect", "episodes"] == 4
    assert col.loc["useless", "auroc_lo"] <= col.loc["useless", "auroc"] <= col.loc["useless", "auroc_hi"]


def test_cluster_bootstrap_resamples_whole_episodes():
    c = riskstudy._Clusters.of(np.array([0, 0, 1, 1, 1, 2]))
    idx = c.resample(np.random.default_rng(0))
    groups = np.array([0, 0, 1, 1, 1, 2])[idx]
    for g in set(groups):  # each drawn episode comes with all of its states
        assert (groups == g).sum() % {0: 2, 1: 3, 2: 1}[g] == 0


def test_perturbed_expert_rollout_logs_every_acting_state():
    rows, images = riskstudy.rollouts(["perturbed_expert", "random"], ["oval"], 1, seed=0, image_size=64,
                                      env_kwargs={"duration": 6.0}, workers=1, progress=False)
    assert len(rows) == len(images) and images.dtype == np.uint8
    assert set(rows["policy"]) == {"perturbed_expert", "random"}
    for _, ep in rows.groupby("episode_id"):
        assert ep["t"].tolist() == list(range(len(ep))) and ep["steps_to_end"].iloc[-1] == 1
    assert {"gap", "ttc", "lateral_offset", "others_in_view", "speed", "throttle", "steering"} <= set(rows.columns)


def test_cost_is_cpu_time_with_one_thread_not_wall_time():
    """A call that sleeps costs wall time but no CPU; a call that computes costs CPU; another thread
    burning CPU meanwhile is not counted."""
    import threading
    import time

    import torch

    def sleeper(images, infos):
        time.sleep(0.01)

    def worker(images, infos):
        x = 0.0
        for i in range(20000):
            x += i * 0.5
        return x

    stop = threading.Event()
    busy = threading.Thread(target=lambda: [None for _ in iter(lambda: stop.is_set(), True)], daemon=True)
    busy.start()  # another thread of this process, busy all along
    threads = torch.get_num_threads()
    try:
        cost = riskstudy.cost_ms_per_state({"sleeper": sleeper, "worker": worker}, np.zeros((4, 3, 8, 8)), [{}] * 4, calls=5)
    finally:
        stop.set()
        busy.join()
    assert cost["sleeper"] < 1.0  # 5 ms of sleep per state (wall time) are not counted
    assert cost["worker"] > cost["sleeper"]
    assert torch.get_num_threads() == threads  # restored


def _many_rows(episodes=40, seed=0):
    """Episodes of 20 states, a third ending in a collision: enough positives for a bootstrap."""
    rng = np.random.default_rng(seed)
    rows = []
    for e in range(episodes):
        end = "collision" if e % 3 == 0 else "time"
        for t in range(20):
            rows.append({"episode_id": e, "t": t, "termination": end, "steps_to_end": 20 - t, "speed": rng.random(),
                         "gap": np.inf, "ttc": np.inf, "lateral_offset": 0.0, "map": "track"})
    return riskstudy.add_labels(pd.DataFrame(rows), [5])


def test_auroc_from_ranks_is_sklearns_with_ties():
    from sklearn.metrics import roc_auc_score

    rng = np.random.default_rng(3)
    y, s = rng.integers(0, 2, 500), rng.integers(0, 7, 500).astype(float)  # many ties
    assert abs(riskstudy.auroc_ranks(y, s) - roc_auc_score(y, s)) < 1e-12
    assert np.isnan(riskstudy.auroc_ranks(np.zeros(5), s[:5]))


class _Noisy:
    """A stochastic 'estimator': the label's signal plus noise from torch's stream (as MC dropout's masks)."""

    stochastic = True

    def __init__(self, y, strength):
        self.y, self.strength = y, strength

    def __call__(self, images, infos):
        import torch

        from uarl.risk.estimators import RiskOutput

        idx = np.asarray(images, dtype=int)
        s = self.strength * self.y[idx] + torch.randn(len(idx), dtype=torch.float64).numpy()
        return RiskOutput(s, s)


class _Fixed(_Noisy):
    stochastic = False


def test_signal_draws_are_independent_seeded_draws_of_the_stochastic_signals_only():
    rows = _many_rows()
    y = rows["collision_5"].to_numpy()
    est = {"mc": _Noisy(y, 1.0), "det": _Fixed(y, 1.0)}
    idx, infos = np.arange(len(rows)), [{}] * len(rows)
    first = riskstudy.compute_signals(est, idx, infos, seed=7, progress=False)
    draws = riskstudy.compute_signal_draws(est, idx, infos, seed=7, draws=3, first=first, progress=False)
    assert set(draws) == {"mc"} and draws["mc"].shape == (3, len(rows))
    assert np.array_equal(draws["mc"][0], first["mc"])  # draw 0 is the tables' draw
    assert not np.allclose(draws["mc"][1], draws["mc"][2])  # other seeds, other draws
    again = riskstudy.compute_signal_draws(est, idx, infos, seed=7, draws=3, progress=False)  # draw 0 recomputed
    assert np.array_equal(again["mc"], draws["mc"])  # the same seeds, the same draws


def test_draw_tables_see_the_draw_noise_and_tell_a_stronger_signal_apart(tmp_path):
    rows = _many_rows()
    y = rows["collision_5"].to_numpy()
    idx, infos = np.arange(len(rows)), [{}] * len(rows)
    est = {"paper": _Noisy(y, 1.0), "same": _Noisy(y, 1.0), "strong": _Noisy(y, 3.0)}
    draws = riskstudy.compute_signal_draws(est, idx, infos, seed=0, draws=4, progress=False)
    riskstudy.save_draws(tmp_path / "d.csv.gz", draws)
    back = riskstudy.load_draws(tmp_path / "d.csv.gz")
    assert set(back) == set(draws) and all(np.allclose(back[n], draws[n], rtol=1e-5) for n in draws)

    tab = riskstudy.draw_table(rows, draws, [5], folds=4).set_index(["signal", "outcome"])
    paper = tab.loc[("paper", "collision")]
    assert paper["draws"] == 4 and paper["auroc_sd"] > 0 and paper["auroc_min"] < paper["auroc_mean"] < paper["auroc_max"]
    assert 0 < paper["spearman_between_draws"] < 1  # two draws order the states alike, not identically
    assert paper["positives"] == y.sum() and paper["states"] == len(rows)
    # speed here is noise: the label's signal adds to it, the stronger one more, each draw a little differently
    assert 0 < paper["gain_mean"] < tab.loc[("strong", "collision"), "gain_mean"] and paper["gain_sd"] > 0

    diff = riskstudy.draw_difference(rows, draws, [5], n_boot=200, seed=0).set_index(["signal", "outcome"])
    assert set(diff.index.get_level_values("signal")) == {"same", "strong"} and (diff["vs"] == "paper").all()
    same, strong = diff.loc[("same", "collision")], diff.loc[("strong", "collision")]
    assert same["diff_lo"] < 0 < same["diff_hi"]  # the same estimator: no difference
    assert strong["diff_lo"] > 0 and abs(strong["diff"] - (strong["auroc"] - strong["auroc_vs"])) < 1e-12
    # the interval holds the draws' noise: wider than one with the draws held fixed
    fixed = riskstudy.draw_difference(rows, {n: d[:1] for n, d in draws.items()}, [5], n_boot=200, seed=0)
    fixed = fixed.set_index(["signal", "outcome"]).loc[("same", "collision")]
    assert same["diff_hi"] - same["diff_lo"] > fixed["diff_hi"] - fixed["diff_lo"]
    with pytest.raises(ValueError, match="reference='nope'.*allowed"):
        riskstudy.draw_difference(rows, draws, [5], n_boot=10, seed=0, reference="nope")
