import numpy as np

from uarl.scenario.data import CollectConfig, collect
from uarl.scenario.expert import IDMExpert, expert_statistics
from uarl.scenario.sim import STEERING_RANGE, make_env


def test_recorded_action_is_the_applied_action():
    env = make_env("track")
    env.reset(seed=5)
    expert = IDMExpert()
    for _ in range(50):
        action = expert(env)
        assert env.action_space.contains(action)
        env.step(action)
        applied = env.unwrapped.vehicle.action["steering"]
        assert np.isclose(applied, action[1] * STEERING_RANGE[1], atol=1e-6)


def test_expert_over_50_episodes_is_safe_and_keeps_speed():
    cfg = CollectConfig(("track", "large", "oval"), 17, 64, 0, {"duration": 40.0}, workers=2)  # 51 episodes on 3 maps
    episodes = collect(cfg, progress=False).episodes
    stats = expert_statistics(episodes, speed_limit=10.0).loc["all"]
    print(stats)
    assert stats.episodes == 51
    assert stats.collision_rate <= 0.05
    assert stats.off_road_rate == 0.0
    assert stats.mean_speed >= 5.0
