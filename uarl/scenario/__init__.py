"""What the scenario is called and its defaults, without the simulator (``uarl.scenario.sim`` builds it).

The config, the analysis and anything that only needs names and numbers import this module, not
highway-env or pygame.
"""

ENV_ID = "uarl/Town-v0"

MAP_NAMES = ("track", "large", "oval")
"""highway-env's three racetrack layouts (``uarl.scenario.sim.MAPS`` builds them)."""

MIN_IMAGE_SIZE = 32

SCENARIO = {"duration": 40.0, "max_distance": 300.0, "other_vehicles": 4, "obstacles": 3, "waypoint_tolerance": 2.5,
            "obstacle_min_gap": 35.0}
"""The scenario's defaults, the one source for ``TownEnv.default_config`` and ``uarl.config.EnvConfig``."""


def register() -> None:
    """Register ``uarl/Town-v0`` with gymnasium (lazily: the simulator loads at the first ``gym.make``)."""
    import gymnasium as gym

    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="uarl.scenario.sim:TownEnv", max_episode_steps=None)
