"""The lane-frame affordances (``uarl.scenario.affordances``, set ``lane``) against hand-computed cases on a bend."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uarl.scenario import affordances as A
from uarl.scenario.sim import ParkedCar, make_env

SEGMENT = ("d", "e")
"""On ``track``: a half circle of two lanes, radii 15 m (lane 0) and 20 m (lane 1), 5 m wide."""


def _bend(objects: list[tuple[int, float]], ego_s: float = 5.0, ego_lane: int = 1):
    """``track`` with the ego on lane ``ego_lane`` of the bend at ``ego_s`` (on its centre, along it) and parked cars
    at (lane, angle of arc in rad past the ego) each; no other vehicle."""
    env = make_env("track", 64)
    env.reset(seed=0)
    town = env.unwrapped
    net = town.road.network
    ego = town.vehicle
    lane = net.get_lane((*SEGMENT, ego_lane))
    assert abs(lane.radius - (15.0 if ego_lane == 0 else 20.0)) < 1e-9
    ego.position = lane.position(ego_s, 0.0)
    ego.heading = lane.heading_at(ego_s)
    ego.lane_index, ego.lane = (*SEGMENT, ego_lane), lane
    ego.speed = 8.0
    town.road.vehicles = [ego]
    town.road.objects = []
    phi0 = ego_s / lane.radius
    for k, phi in objects:
        other = net.get_lane((*SEGMENT, k))
        s = (phi0 + phi) * other.radius
        town.road.objects.append(ParkedCar(town.road, other.position(s, 0.0), other.heading_at(s)))
    return env


def test_an_object_in_the_ego_lane_20_m_ahead_on_a_20_m_radius_reads_lateral_0_and_in_lane():
    env = _bend([(1, 20.0 / 20.0)])  # 20 m of arc ahead on the 20 m lane
    lane = A.raw_lane(env)
    assert lane["obj1_present"] == 1.0
    assert lane["obj1_along"] == pytest.approx(20.0, abs=1e-6)
    assert lane["obj1_offset"] == pytest.approx(0.0, abs=1e-6)
    assert lane["obj1_closing"] == pytest.approx(8.0, abs=1e-6)  # parked: the ego's whole speed along the road
    assert lane["gap"] == pytest.approx(20.0 - (env.unwrapped.vehicle.LENGTH + ParkedCar.LENGTH) / 2, abs=1e-6)
    assert lane["inv_ttc"] == pytest.approx(8.0 / lane["gap"], abs=1e-6)
    # the ego-frame set sees it ~10 m to the side (d^2 / 2R with the chord), outside its straight path
    ego = A.raw(env)
    assert abs(ego["obj1_lateral"]) == pytest.approx(20 * (1 - math.cos(1.0)), abs=1e-6)
    assert abs(ego["obj1_lateral"]) > 9.0 and ego["gap"] == A.GAP_CLIP


def test_an_object_in_the_next_lane_reads_one_lane_width_and_is_out_of_the_path():
    env = _bend([(0, 1.0)])  # the same angle ahead, on the 15 m lane (the inner one)
    lane = A.raw_lane(env)
    assert lane["obj1_present"] == 1.0
    assert abs(lane["obj1_offset"]) == pytest.approx(5.0, abs=1e-6)
    assert lane["obj1_along"] == pytest.approx(20.0, abs=1e-6)  # measured along the ego's lane
    assert lane["gap"] == A.GAP_CLIP and lane["closing"] == 0.0 and lane["inv_ttc"] == 0.0
    # the ego in the inner lane reads the outer car on the other side, and itself in-lane for a car there
    inner = A.raw_lane(_bend([(1, 1.0)], ego_lane=0))
    assert abs(inner["obj1_offset"]) == pytest.approx(5.0, abs=1e-6)
    assert np.sign(inner["obj1_offset"]) == -np.sign(lane["obj1_offset"])


def test_objects_are_listed_nearest_along_the_road_first_from_behind_to_the_cameras_reach():
    # 15 m ahead, 3 m behind, 35 m ahead (past the camera's 28 m: not listed)
    env = _bend([(1, 15.0 / 20), (1, -3.0 / 20), (1, 35.0 / 20)], ego_s=10.0)
    lane = A.raw_lane(env)
    assert lane["obj1_along"] == pytest.approx(-3.0, abs=1e-6)
    assert lane["obj2_along"] == pytest.approx(15.0, abs=1e-6)
    assert lane["obj3_present"] == 0.0 and lane["obj3_along"] == A.AHEAD_M
    assert lane["gap"] == pytest.approx(15.0 - 4.5, abs=0.6)  # the nearest ahead in the lane, not the one behind


def test_the_route_runs_across_segments():
    """A car past the end of the ego's segment is measured by arc length through the next one."""
    env = _bend([], ego_s=55.0)
    town = env.unwrapped
    net = town.road.network
    ego_lane = town.vehicle.lane
    rest = ego_lane.length - 55.0
    nxt = net.get_lane(net.next_lane(town.vehicle.lane_index, position=ego_lane.position(ego_lane.length, 0.0)))
    town.road.objects.append(ParkedCar(town.road, nxt.position(10.0, 0.0), nxt.heading_at(10.0)))
    lane = A.raw_lane(env)
    assert lane["obj1_along"] == pytest.approx(rest + 10.0, abs=1e-6)
    assert lane["obj1_offset"] == pytest.approx(0.0, abs=1e-6)


def test_both_sets_share_the_road_entries_and_scale_to_order_one():
    env = make_env("oval", 64)
    env.reset(seed=4)
    ego, lane = A.get("ego"), A.get("lane")
    e, l_ = ego(env), lane(env)
    assert len(l_) == len(A.LANE_NAMES) == len(ego)
    for n in A.ROAD:
        assert e[ego.names.index(n)] == l_[lane.names.index(n)]
    assert np.all(np.abs(l_) <= 3.0)
    assert lane.events == ("obj1_present", "obj2_present", "obj3_present")
    with pytest.raises(ValueError, match="perception.affordances='car'.*allowed: \\['ego', 'lane', 'lane_view'\\]"):
        A.get("car")


def test_the_view_set_reads_the_lane_frame_within_the_cameras_reach():
    """``lane_view``: in the ego's lane 20 m ahead on the 20 m radius reads offset 0 and in the path, as ``lane``;
    the next lane one lane width."""
    env = _bend([(1, 20.0 / 20.0), (0, 10.0 / 20.0)])
    view = A.raw_lane_view(env)
    assert view["obj1_ahead"] == pytest.approx(10.0, abs=1e-6) and abs(view["obj1_offset"]) == pytest.approx(5.0, abs=1e-6)
    assert view["obj2_ahead"] == pytest.approx(20.0, abs=1e-6) and view["obj2_offset"] == pytest.approx(0.0, abs=1e-6)
    assert view["obj2_closing"] == pytest.approx(8.0, abs=1e-6)
    assert view["gap"] == pytest.approx(20.0 - (env.unwrapped.vehicle.LENGTH + ParkedCar.LENGTH) / 2, abs=1e-6)
    assert view["inv_ttc"] == pytest.approx(8.0 / view["gap"], abs=1e-6)
    assert view["obj3_present"] == 0.0 and view["obj3_ahead"] == A.AHEAD_M


def test_the_view_set_leaves_out_what_the_frame_does_not_show_and_lists_objects_in_road_order():
    # 33 m ahead in the lane (past the camera's 28 m), 3 m behind (alongside), 8 m behind (out of the list)
    env = _bend([(1, 33.0 / 20), (1, -3.0 / 20), (1, -8.0 / 20)], ego_s=10.0)
    lane, view = A.raw_lane(env), A.raw_lane_view(env)
    assert lane["closing"] == pytest.approx(8.0, abs=1e-6) and lane["gap"] < A.GAP_CLIP  # ``lane`` sees 33 m ahead
    assert view["gap"] == A.GAP_CLIP and view["closing"] == 0.0 and view["inv_ttc"] == 0.0
    assert view["obj1_ahead"] == pytest.approx(-3.0, abs=1e-6) and view["obj2_present"] == 0.0
    # road order, not |distance|: 4 m behind comes before 3 m ahead (``lane`` lists the nearer one first)
    env = _bend([(1, 3.0 / 20), (1, -4.0 / 20)], ego_s=10.0)
    view, lane = A.raw_lane_view(env), A.raw_lane(env)
    assert [view["obj1_ahead"], view["obj2_ahead"]] == pytest.approx([-4.0, 3.0], abs=1e-6)
    assert [lane["obj1_along"], lane["obj2_along"]] == pytest.approx([3.0, -4.0], abs=1e-6)
    vec = A.get("lane_view")(env)
    assert len(vec) == len(A.VIEW_NAMES) and np.all(np.abs(vec) <= 3.0)
