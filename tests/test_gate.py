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
