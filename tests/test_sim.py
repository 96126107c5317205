import math
import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from conftest import assert_not_blank

from uarl.scenario.sim import EGO_COLOR, ENV_ID, MAPS, ParkedCar, TownEnv, make_env


@pytest.mark.parametrize("map_name", sorted(MAPS))
def test_observation_is_a_real_ego_camera_frame(map_name):
    env = make_env(map_name, image_size=48)
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    assert obs["image"].shape == (3, 48, 48)
    assert_not_blank(obs["image"])
    assert obs["speed"].shape == (1,) and obs["speed"][0] > 0
    for key in ("speed", "crashed", "off_road", "distance", "lateral_offset"):
        assert key in info


def test_env_checker_passes():
    from gymnasium.utils.env_checker import check_env

    env = gym.make(ENV_ID, config={"map": "track"})
    check_env(env.unwrapped, skip_render_check=True)


def test_ego_faces_up_at_a_fixed_pixel_whatever_its_heading():
    env = make_env("track", image_size=64)
    env.reset(seed=0)
    town = env.unwrapped
    row, col = int(64 * town.config["camera_ego_row"]), 32
    headings = []
    for _ in range(40):  # drives through a bend: the heading changes, the ego pixel does not
        obs, *_ = env.step(np.array([0.3, -0.3], dtype=np.float32))
        headings.append(town.vehicle.heading)
        assert tuple(obs["image"][:, row, col]) == EGO_COLOR
        # the ego is longer than wide and points up: green above and below, not far sideways
        assert tuple(obs["image"][:, row - 3, col]) == EGO_COLOR
        assert tuple(obs["image"][:, row, col + 3]) != EGO_COLOR
    assert np.ptp(headings) > 0.3


def test_frames_are_real_with_sdl_videodriver_dummy():
    code = (
        "import numpy as np; from uarl.scenario.sim import make_env; e = make_env('oval'); o, _ = e.reset(seed=1);"
        "im = o['image']; print(im.std(), len(np.unique(im.reshape(3, -1).T, axis=0)))"
    )
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    std, colours = out.stdout.split()
    assert float(std) > 10 and int(colours) >= 3


def test_collision_with_a_parked_car_is_reported_with_impact_speed():
    env = make_env("oval", obstacles=0, other_vehicles=0)
    env.reset(seed=0)
    town: TownEnv = env.unwrapped
    ego = town.vehicle
    ahead = ego.position + 12.0 * np.array([math.cos(ego.heading), math.sin(ego.heading)])
    town.road.objects.append(ParkedCar(town.road, ahead, ego.heading))
    info, terminated = {}, False
    for _ in range(30):
        _, _, terminated, truncated, info = env.step(np.array([1.0, 0.0], dtype=np.float32))
        if terminated:
            break
    assert terminated and info["crashed"] and info["termination"] == "collision"
    assert info["hit"] == "obstacle"
    assert 3.0 < info["impact_speed"] < 15.0
    # the object hit, in the ego's frame: just ahead on its heading line (bumpers touch), standing still
    g = town.hit_geometry()
    assert g["hit_where"] == "ahead" and g["hit_speed"] == 0.0
    assert 0.0 < g["hit_forward"] <= (ego.LENGTH + ParkedCar.LENGTH) / 2 + 0.5 and abs(g["hit_lateral"]) < 1.0


def test_the_hit_geometry_names_an_object_beside_or_behind_the_ego():
    env = make_env("oval", obstacles=0, other_vehicles=0)
    env.reset(seed=0)
    town: TownEnv = env.unwrapped
    ego = town.vehicle
    c, s = math.cos(ego.heading), math.sin(ego.heading)
    behind = ParkedCar(town.road, ego.position - 5.0 * np.array([c, s]), ego.heading)
    town.road.objects.append(behind)
    assert town.hit_geometry()["hit_where"] == "behind" and town.hit_geometry()["hit_forward"] == pytest.approx(-5.0)
    behind.position = ego.position + 2.5 * np.array([-s, c])  # 2.5 m to the ego's right (lateral grows rightwards)
    g = town.hit_geometry()
    assert g["hit_where"] == "alongside" and g["hit_lateral"] == pytest.approx(2.5) and g["hit_forward"] == pytest.approx(0.0, abs=1e-9)


def test_leaving_the_road_terminates():
    env = make_env("oval", obstacles=0, other_vehicles=0)
    env.reset(seed=0)
    for _ in range(60):
        _, _, terminated, _, info = env.step(np.array([0.5, 1.0], dtype=np.float32))
        if terminated:
            break
    assert terminated and info["off_road"] and info["termination"] == "off_road"
    assert not info["crashed"]


def test_distance_and_truncation():
    env = make_env("oval", obstacles=0, other_vehicles=0, max_distance=30.0, duration=100.0)
    env.reset(seed=0)
    distances = []
    for _ in range(100):
        _, reward, terminated, truncated, info = env.step(np.array([0.2, 0.0], dtype=np.float32))
        distances.append(info["distance"])
        if terminated or truncated:
            break
    assert truncated and not terminated and info["termination"] == "distance"
    assert np.all(np.diff(distances) > 0) and distances[-1] >= 30.0


def test_same_seed_same_episode_start():
    a = make_env("track").reset(seed=11)[0]["image"]
    b = make_env("track").reset(seed=11)[0]["image"]
    c = make_env("track").reset(seed=12)[0]["image"]
    assert np.array_equal(a, b) and not np.array_equal(a, c)


@pytest.mark.parametrize(
    "kwargs, match",
    [({"map_name": "town99"}, r"map='town99'.*allowed"), ({"image_size": 16}, r"image_size=16.*>= 32")],
)
def test_bad_scenario_parameters_fail_with_their_name(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_env(**kwargs)


def test_braking_stops_the_ego_without_reversing():
    env = make_env("oval", obstacles=0, other_vehicles=0)
    env.reset(seed=0)
    for _ in range(30):
        obs, _, terminated, truncated, info = env.step(np.array([-1.0, 0.0], dtype=np.float32))
        assert info["speed"] >= 0.0
    assert info["speed"] == 0.0 and obs["speed"][0] == 0.0 and not terminated


def test_a_crashed_vehicle_is_drawn_like_any_other_of_its_kind():
    from highway_env.vehicle.behavior import IDMVehicle

    from uarl.scenario.sim import TRAFFIC_COLOR, pixels_of_others

    env = make_env("oval", obstacles=0, other_vehicles=0)
    env.reset(seed=0)
    town = env.unwrapped
    ego = town.vehicle
    ahead = ego.position + 10.0 * np.array([math.cos(ego.heading), math.sin(ego.heading)])
    other = IDMVehicle(town.road, ahead, ego.heading, speed=0.0)
    town.road.vehicles.append(other)
    before = town.observation_type.observe()["image"]
    other.crashed = True
    after = town.observation_type.observe()["image"]
    assert np.array_equal(before, after)  # the crash flag does not show
    assert pixels_of_others(after) > 0
    assert np.all(after.reshape(3, -1).T[np.all(before.reshape(3, -1).T == TRAFFIC_COLOR, axis=1)] == TRAFFIC_COLOR)


@pytest.mark.parametrize("action", [np.array([np.nan, 0.0]), np.array([0.2, np.inf]), np.zeros(3), np.zeros((1, 2)), [0.1]])
def test_bad_actions_fail_before_they_act_and_leave_the_env_usable(action):
    env = make_env("oval")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action=.*2 finite numbers"):
        env.step(action)
    obs, *_ , info = env.step(np.array([0.2, 0.0], np.float32))
    assert np.isfinite(info["speed"]) and np.isfinite(env.unwrapped.vehicle.position).all()
    assert_not_blank(obs["image"])


def test_surroundings_report_the_gap_and_time_to_collision_ahead():
    env = make_env("oval", obstacles=0, other_vehicles=0)
    _, info = env.reset(seed=0)
    assert info["gap"] == math.inf and info["ttc"] == math.inf and info["others_in_view"] == 0
    town: TownEnv = env.unwrapped
    ego = town.vehicle
    ahead = ego.position + 15.0 * np.array([math.cos(ego.heading), math.sin(ego.heading)])
    town.road.objects.append(ParkedCar(town.road, ahead, ego.heading))
    s = town.surroundings()
    assert s["gap"] == pytest.approx(15.0 - (ego.LENGTH + ParkedCar.LENGTH) / 2, abs=0.01)
    assert s["ttc"] == pytest.approx(s["gap"] / ego.speed, rel=1e-6) and s["others_in_view"] == 1


@pytest.mark.parametrize("config, match", [
    ({"dration": 10.0}, r"unknown key\(s\) \['dration'\]"),
    ({"duration": float("nan")}, "duration=nan: must be a finite number > 0"),
    ({"other_vehicles": -1}, "other_vehicles=-1: must be an integer >= 0"),
    ({"obstacles": True}, "obstacles=True: must be an integer"),
    ({"initial_speed": [6.0, 3.0]}, "initial_speed"),
])
def test_the_registered_env_refuses_bad_configs(config, match):
    import gymnasium as gym

    with pytest.raises(ValueError, match=match):
        gym.make("uarl/Town-v0", config=config, disable_env_checker=True)


def test_the_scenario_has_one_source_of_defaults():
    from uarl.config import EnvConfig
    from uarl.scenario.sim import SCENARIO, TownEnv

    env, cfg = EnvConfig(), TownEnv.default_config()
    for k in ("max_distance", "other_vehicles", "obstacles", "waypoint_tolerance"):
        assert getattr(env, k) == cfg[k] == SCENARIO[k]


@pytest.mark.parametrize("map_name", sorted(MAPS))
def test_the_pruned_lane_and_neighbour_searches_are_highway_envs_bit_for_bit(map_name):
    """uarl.scenario.fastroad: the closest lane of random poses over the whole map (and far off it), the
    neighbours of every vehicle on its own and the adjacent lanes, and whole expert episodes, the same as
    highway-env's own searches give."""
    from highway_env.road.road import Road, RoadNetwork

    from uarl.scenario.expert import IDMExpert
    from uarl.scenario.fastroad import FastRoad, FastRoadNetwork

    fast, orig = make_env(map_name), make_env(map_name, exact_search_shortcuts=False)
    fast.reset(seed=3)
    orig.reset(seed=3)
    road = fast.unwrapped.road
    assert type(road) is FastRoad and type(road.network) is FastRoadNetwork and type(orig.unwrapped.road) is Road
    net = road.network
    pts = np.array([lane.position(s, 0) for lane in net.lanes_list() for s in np.linspace(0, lane.length, 5)])
    lo, hi = pts.min(0) - 30, pts.max(0) + 30
    rng = np.random.default_rng(0)
    for _ in range(1500):
        p = rng.uniform(lo, hi)
        if rng.random() < 0.3:  # on or near a lane, where the candidates are close
            lane = net.lanes_list()[rng.integers(len(net.lanes_list()))]
            p = lane.position(rng.uniform(-3, lane.length + 3), rng.uniform(-3, 3))
        h = None if rng.random() < 0.2 else rng.uniform(-4, 4)
        assert net.get_closest_lane_index(p, h) == RoadNetwork.get_closest_lane_index(net, p, h)
    expert, steps = IDMExpert(), 0
    for env in (fast, orig):
        env.reset(seed=5)
    road, net = fast.unwrapped.road, fast.unwrapped.road.network  # reset builds a new road
    assert type(road) is FastRoad
    done = False
    while not done and steps < 400:
        for v in road.vehicles:
            lanes = [v.lane_index, *net.side_lanes(v.lane_index)]
            for li in lanes:
                assert road.neighbour_vehicles(v, li) == Road.neighbour_vehicles(road, v, li)
        action = expert(fast)
        a, b = fast.step(action), orig.step(action)
        assert np.array_equal(a[0]["image"], b[0]["image"]) and a[1:4] == b[1:4] and a[4].keys() == b[4].keys()
        assert [(v.position.tolist(), v.heading, v.speed, v.lane_index) for v in road.vehicles] == \
               [(v.position.tolist(), v.heading, v.speed, v.lane_index) for v in orig.unwrapped.road.vehicles]
        done, steps = a[2] or a[3], steps + 1
    assert steps > 100  # the expert drives: a long episode was compared
    from highway_env.road.lane import StraightLane

    far = StraightLane([1000.0, 1000.0], [1100.0, 1000.0])
    net.get_closest_lane_index(np.array([1050.0, 1001.0]), 0.0)  # bounds built without the new lane
    net.add_lane("far_a", "far_b", far)  # a lane added later is searched too
    assert net.get_closest_lane_index(np.array([1050.0, 1001.0]), 0.0) == ("far_a", "far_b", 0) == \
        RoadNetwork.get_closest_lane_index(net, np.array([1050.0, 1001.0]), 0.0)
