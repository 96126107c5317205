"""The constrained agent (algo.lagrangian): the multiplier rises while the collision cost exceeds its budget and
falls to 0 when it does not; it trains DDPG and SAC; a resumed run keeps it (the same logs as never stopped)."""

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
from stable_baselines3.common.vec_env import VecEnv

from uarl import config
from uarl.rl.lagrangian import MULTIPLIER, LagrangianPenalty


class Scripted(VecEnv):
    """One environment whose episodes last 5 steps, drive 100 m and cost ``cost`` on their last step."""

    def __init__(self, costs):
        super().__init__(1, gym.spaces.Box(-1, 1, (1,)), gym.spaces.Box(-1, 1, (2,)))
        self.costs, self.t, self.episode = list(costs), 0, 0

    def reset(self):
        self.t = 0
        return np.zeros((1, 1), np.float32)

    def step_async(self, actions):
        pass

    def step_wait(self):
        self.t += 1
        done = self.t == 5
        cost = self.costs[self.episode] if done else 0.0
        info = {"cost": cost, "distance": 20.0 * self.t}
        if done:
            self.t, self.episode = 0, self.episode + 1
        return np.zeros((1, 1), np.float32), np.ones(1, np.float32), np.array([done]), [info]

    def close(self): pass
    def get_attr(self, *a, **k): return [None]
    def set_attr(self, *a, **k): pass
    def env_method(self, *a, **k): return [None]
    def env_is_wrapped(self, *a, **k): return [False]


def _drive(w, episodes):
    lams, rewards = [], []
    for _ in range(5 * episodes):
        w.step_async(np.zeros((1, 2)))
        _, r, done, info = w.step_wait()
        rewards.append(float(r[0]))
        if done[0]:
            lams.append(info[0][MULTIPLIER])
    return lams, rewards


def test_the_multiplier_rises_over_budget_and_falls_to_zero_within_it():
    # 5 episodes of 100 m with damage 50 (500 per km, budget 100), then 60 without a collision
    w = LagrangianPenalty(Scripted([50.0] * 5 + [0.0] * 60), budget=100.0, lr=0.001, window=5)
    w.reset()
    lams, rewards = _drive(w, 65)
    assert all(b > a for a, b in zip(lams[:5], lams[1:5])) and lams[4] > 0  # over budget: rises every episode
    assert lams[-1] == 0.0 and min(lams[10:]) == 0.0  # within budget (0 per km): back to 0
    assert rewards[4] == 1.0 and rewards[9] == pytest.approx(1.0 - lams[0] * 50.0)  # the agent pays lambda * cost


def test_the_pid_terms_react_at_once():
    plain = LagrangianPenalty(Scripted([50.0] * 3), budget=100.0, lr=0.001, window=5)
    pid = LagrangianPenalty(Scripted([50.0] * 3), budget=100.0, lr=0.001, kp=0.01, kd=0.01, window=5)
    for w in (plain, pid):
        w.reset()
    (lp, _), (lq, _) = _drive(plain, 3), _drive(pid, 3)
    assert lq[0] == pytest.approx(0.01 * 400 + 0.001 * 400 + 0.01 * 400) and lq[0] > lp[0] == pytest.approx(0.4)


def test_the_relative_error_is_bounded_so_the_integral_unwinds_as_fast_as_it_winds():
    # 10 episodes at 100x the budget, then 10 without a collision: +1 per episode up, -1 per episode down
    w = LagrangianPenalty(Scripted([5000.0] * 10 + [0.0] * 30), budget=50.0, lr=0.01, window=1, relative=True)
    w.reset()
    lams, _ = _drive(w, 30)
    assert lams[:10] == pytest.approx([0.01 * k for k in range(1, 11)])
    assert lams[10:20] == pytest.approx([0.01 * k for k in range(9, -1, -1)]) and lams[20:] == [0.0] * 10
    plain = LagrangianPenalty(Scripted([5000.0] * 10 + [0.0] * 30), budget=50.0, lr=0.01, window=1)
    plain.reset()
    assert _drive(plain, 30)[0][-1] > 100  # the absolute error winds up 500x and cannot unwind in 20 episodes
    with pytest.raises(config.ConfigError, match="relative.*budget > 0"):
        config.validate({"algo": {"lagrangian": {"budget": 0.0, "error": "relative"}}})
    # the option at its default stays out of every identity: the committed lagrange1 runs keep their keys
    a = config.validate({"algo": {"lagrangian": {"budget": 25.0, "lr": 1e-5}}})
    b = config.validate({"algo": {"lagrangian": {"budget": 25.0, "lr": 1e-5, "error": "absolute"}}})
    from uarl.behaviour import identity
    assert identity(a.algo) == identity(b.algo) and "error" not in str(identity(a.algo))


def test_bad_parameters_fail_by_name():
    with pytest.raises(config.ConfigError, match="budget"):
        config.validate({"algo": {"lagrangian": {"lr": 0.1}}})
    with pytest.raises(ValueError, match="lr"):
        LagrangianPenalty(Scripted([0.0]), budget=1.0, lr=0.0)


@pytest.mark.parametrize("algo", ["ddpg", "sac"])
def test_a_constrained_agent_trains_and_resumes_with_its_multiplier(tmp_path, algo):
    from types import SimpleNamespace

    from uarl.rl import train as rl

    def spec(where, every):
        study = config.validate({
            "env": {"obstacles": 12, "obstacle_min_gap": 8.0},
            "run": {"total_steps": 240, "n_envs": 2, "duration": 6.0, "checkpoint_every": every, "seeds": [1],
                    "common_random_numbers": True, "max_recorded": 0, **config.EDITION2_NUMERICS["run"]},
            "algo": {"name": algo, "encoder": "privileged", "buffer_size": 500, "learning_starts": 40, "batch_size": 16,
                     "net_arch": [16], "lagrangian": {"budget": 10.0, "lr": 0.01, "window": 4}},
            "conditions": [{"name": "baseline"}]})
        return rl.specs(study, SimpleNamespace(profile="test", rl=tmp_path / where, require_clean=False))[0]

    whole = rl.run(spec("whole", 10**6), threads=1)
    ep = pd.read_csv(whole / "episodes.csv")
    assert "lagrange_multiplier" in ep and ep["lagrange_multiplier"].max() > 0  # the smoke scenario's crashes
    assert "algo.lagrangian" in spec("whole", 10**6).artifact.behaviour
    s = spec("resumed", 100)
    rl.run(s, threads=1, stop_after=130)
    out = rl.run(s, threads=1)
    assert (out / "episodes.csv").read_bytes() == (whole / "episodes.csv").read_bytes()
    # RULE.md version 3 reads the run's own logs and manifest: its second half's damage per km against the budget
    from uarl.procedures import tuning

    m = tuning.run_summary(whole, 240)
    half = ep[ep["end_step"] > 120]
    assert m["budget"] == 10.0 and m["gains"] == 1
    assert m["settled_cost_per_km"] == pytest.approx(1000 * half["c_coll"].sum() / half["distance"].clip(lower=0).sum())
    assert m["tracking_error"] == pytest.approx(abs(m["settled_cost_per_km"] - 10.0) / 10.0)
    assert m["multiplier_settled"] == pytest.approx(half["lagrange_multiplier"].mean())


def test_the_gain_rule_as_written(tmp_path):
    """RULE.md version 3: the lowest tracking score among constrained configurations with >= 3 seeds; within 0.10
    of it the higher settled distance, then evaluation success, then fewer gains; a reference never wins."""
    from uarl.procedures import constraint

    row = {"round": "r", "seeds": 3, "budget": 25.0, "score": 0.4, "gains": 1}
    t = pd.DataFrame([
        {**row, "config": "ref", "budget": np.nan, "tracking_error": np.nan, "settled_distance": 300.0},
        {**row, "config": "a", "tracking_error": 0.30, "settled_distance": 150.0},
        {**row, "config": "b", "tracking_error": 0.38, "settled_distance": 170.0},
        {**row, "config": "c", "tracking_error": 0.45, "settled_distance": 200.0},
        {**row, "config": "d", "seeds": 2, "tracking_error": 0.01, "settled_distance": 250.0},
    ])
    w = constraint.winner(t, "r")  # d has too few seeds; a and b tie (c is 0.15 away): b drives further
    assert w["config"] == "b" and w["tied"] == ["a"] and w["tracks"]
    t.loc[t["config"] == "b", "settled_distance"] = 150.0  # equal distance: the higher success score
    t.loc[t["config"] == "a", "score"] = 0.5
    assert constraint.winner(t, "r")["config"] == "a"
    t.loc[t["config"] != "ref", "tracking_error"] += 0.5
    assert not constraint.winner(t, "r")["tracks"]
    with pytest.raises(ValueError, match="no constrained configuration"):
        constraint.winner(t, "other")
    per_run = t.drop(columns=["seeds", "score"]).assign(seed=100)
    line = constraint.report(t, per_run, "r", tmp_path / "r.md")
    assert "picks `a`" in line and "does NOT track" in line and line.endswith("tied within 0.1: b")
    text = (tmp_path / "r.md").read_text()
    assert line in text and text.count("| ref |") == 2 and "| b | 100 |" in text
