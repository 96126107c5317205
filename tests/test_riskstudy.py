import numpy as np
import pandas as pd

from uarl.risk import study as riskstudy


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
