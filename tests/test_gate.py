"""The deployment gate: a final policy braking while a signal is high, every gate at the same firing share."""

import numpy as np
import pytest

from uarl.rl import gate
from uarl.risk.estimators import RiskContext


class FullThrottle:
    """The expert's steering at full throttle: it stays on the road and drives fast."""

    name = "full_throttle"

    def __init__(self):
        from uarl.scenario.expert import IDMExpert

        self.expert = IDMExpert()

    def reset(self, env_seed):
        pass

    def __call__(self, obs, env):
        return np.array([1.0, self.expert(env)[1]], np.float32)


def test_a_gate_brakes_while_its_signal_is_high_and_the_sweep_matches_the_shares(tmp_path):
    kw = {"duration": 8.0}
    signals = {"speed": gate.Signal("speed"), "oracle": gate.Signal("oracle", RiskContext(seed=0))}
    table = gate.sweep(FullThrottle(), signals, [0.3], ["track"], 2, 64, kw, progress=False)
    assert list(table["signal"]) == ["speed", "speed", "oracle", "oracle"] and list(table["share"]) == [0, 0.3, 0, 0.3]
    ungated, gated = table.iloc[0], table.iloc[1]
    assert ungated["fired_share"] == 0 and gated["fired_share"] > 0
    # braking whenever the car is fast: it covers less ground than at full throttle
    assert gated["distance_per_episode"] < ungated["distance_per_episode"]
    gate.plot(table.assign(policy="p"), tmp_path / "gate.png")
    assert (tmp_path / "gate.png").stat().st_size > 1000


def test_the_threshold_fires_on_the_share_asked_for_also_where_the_signal_ties():
    rng = np.random.default_rng(0)
    speeds = rng.uniform(0, 12, 1000)
    tied = np.where(rng.random(1000) < 0.9, 0.0, rng.random(1000))  # 0 on 90% of the states, as the oracle's risk
    for values in (tied, rng.random(1000)):
        for share in (0.05, 0.1, 0.2, 0.5):
            thr = gate.threshold(values, speeds, share)
            fires = [(v, s) > thr for v, s in zip(values, speeds)]
            assert sum(fires) == round(share * 1000), (share, thr)
    # a plain quantile of the tied signal fires on 10% at any share above it: the 10% and 20% gates coincide
    assert gate.threshold(tied, speeds, 0.1) != gate.threshold(tied, speeds, 0.2)
    assert gate.threshold(tied, speeds, 0.0) == gate.NEVER and gate.threshold(tied, speeds, 1.0) == (-np.inf, -np.inf)
    # among equal signals, the faster states brake first
    thr = gate.threshold(tied, speeds, 0.2)
    assert thr[0] == 0.0 and ((tied == 0) & (speeds > thr[1])).sum() == 200 - (tied > 0).sum()


def test_an_unknown_signal_or_share_is_refused():
    with pytest.raises(ValueError, match="allowed"):
        gate.Signal("nope")
    with pytest.raises(ValueError, match="shares"):
        gate.sweep(FullThrottle(), {"speed": gate.Signal("speed")}, [0.0], ["track"], 1, 64, {"duration": 2.0})


def test_the_gate_cli_writes_only_from_a_committed_tree_and_refuses_bad_counts(monkeypatch, capsys):
    from uarl import artifacts
    from uarl.procedures import deployment

    monkeypatch.setattr(artifacts, "dirty_files", lambda: ["uarl/x.py"])
    assert deployment.main(["drive2", "perception_ddpg_h2_g99"]) == 2
    assert "written from a committed work tree only; uncommitted: uarl/x.py" in capsys.readouterr().err
    monkeypatch.setattr(artifacts, "dirty_files", lambda: [])
    assert deployment.main(["drive2", "perception_ddpg_h2_g99", "--episodes-per-map", "0"]) == 2
    assert "--episodes-per-map=0: give at least 1" in capsys.readouterr().err
