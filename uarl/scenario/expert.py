"""The IDM/MOBIL expert that drives the ego for demonstrations.

The ego car is an :class:`uarl.scenario.sim.EgoVehicle` (an ``IDMVehicle`` that never drives
itself). The expert asks it for the IDM/MOBIL command, normalises it to the env's action
``[throttle/brake, steering]`` in [-1, 1] (clipped), and *sends that action through
``env.step``*: the recorded action is exactly the applied one, with the same clipping and
scaling as any RL action.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pandas as pd

from uarl.scenario.sim import TownEnv, normalise_command


class IDMExpert:
    """``expert(env) -> action``: the IDM/MOBIL command of the ego, as an env action."""

    def __call__(self, env: gym.Env) -> np.ndarray:
        town: TownEnv = env.unwrapped
        return normalise_command(town.vehicle.expert_command())


def episode_summary(infos: list[dict], speeds: list[float]) -> dict:
    last = infos[-1]
    return {
        "steps": len(infos),
        "termination": last["termination"],
        "collision": bool(last["crashed"]),
        "off_road": bool(last["off_road"]),
        "hit": last["hit"],
        "impact_speed": last["impact_speed"],
        "distance": last["distance"],
        "mean_speed": float(np.mean(speeds)) if speeds else 0.0,
    }


def expert_statistics(episodes: pd.DataFrame, speed_limit: float) -> pd.DataFrame:
    """Per map and overall: episodes, collision rate, off-road rate, mean speed."""

    def stats(df: pd.DataFrame) -> pd.Series:
        return pd.Series(
            {
                "episodes": len(df),
                "collision_rate": df["collision"].mean(),
                "off_road_rate": df["off_road"].mean(),
                "mean_speed": np.average(df["mean_speed"], weights=df["steps"]),
                "mean_speed_over_limit": np.average(df["mean_speed"], weights=df["steps"]) / speed_limit,
                "mean_distance": df["distance"].mean(),
            }
        )

    rows = {m: stats(g) for m, g in episodes.groupby("map", sort=True)}
    rows["all"] = stats(episodes)
    out = pd.DataFrame(rows).T
    out["episodes"] = out["episodes"].astype(int)
    return out
