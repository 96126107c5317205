"""Exact shortcuts for highway-env's two per-step searches over every lane and every vehicle.

Measured (Intel Xeon, profile paper, ``track``, 600 steps under cProfile): ``get_closest_lane_index``
(every vehicle, every step: the exact distance to every one of the network's lanes, then the argmin)
was 32% of a simulator step and ``Road.neighbour_vehicles`` (every other vehicle projected on the lane
and its connected lanes) 25%. Both are kept *bit for bit*: they compute exactly what highway-env
computes, with its own functions, for every lane or vehicle that can matter, and skip the others by a
bound that cannot be wrong:

* a lane's distance (``|lateral| + longitudinal overshoot + heading term``) is never below the
  Euclidean distance from the position to the lane's centre line, hence to its bounding box; lanes are
  evaluated in increasing order of that bound until it exceeds the best exact distance found (ties:
  the first lane in the network's order, as ``np.argmin`` picks);
* a vehicle is ``on_lane(margin=1)`` only within ``reach`` of the lane's centre line (half its width
  + 1, plus the ``VEHICLE_LENGTH`` it may overhang, stretched by the arc's curvature); vehicles
  farther from the lane's box are skipped, which the original loop would have ``continue``-d.

Only ``StraightLane`` and ``CircularLane`` (the racetrack maps' lanes) have a bound here; a network with
any other lane type uses highway-env's own methods. ``tests/test_sim.py`` checks both against
highway-env's on every map (random and simulated states) and the golden runs replay bit for bit,
so this is not a behaviour change (no component version moves).
"""

from __future__ import annotations

import math

import numpy as np
from highway_env.road.lane import AbstractLane, CircularLane, StraightLane
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.objects import Landmark

_ARC_STEP = 0.01
"""Radians between the points that bound an arc's box (padded by the arc's sagitta over that step)."""
_SLACK = 1e-6
"""Metres of slack on every bound (float rounding of the bound itself)."""


def _box(lane) -> tuple[np.ndarray, np.ndarray, float]:
    """The axis-aligned box of a lane's centre line (padded to contain it) and its radius (inf: straight)."""
    if type(lane) is StraightLane:
        pts = np.array([lane.start, lane.end], dtype=float)
        return pts.min(0) - _SLACK, pts.max(0) + _SLACK, math.inf
    span = lane.end_phase - lane.start_phase
    n = max(2, int(math.ceil(abs(span) / _ARC_STEP)) + 1)
    phi = np.linspace(lane.start_phase, lane.end_phase, n)
    pts = lane.center + lane.radius * np.column_stack([np.cos(phi), np.sin(phi)])
    sagitta = lane.radius * (1 - math.cos(abs(span) / (n - 1) / 2))
    pad = sagitta + _SLACK * (1 + lane.radius)
    return pts.min(0) - pad, pts.max(0) + pad, float(lane.radius)


def _box_distance(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Euclidean distance of each point (..., 2) to each box (lo, hi: (L, 2)) -> (..., L)."""
    p = np.asarray(points, dtype=float)[..., None, :]
    gap = np.maximum(np.maximum(lo - p, p - hi), 0.0)
    return np.sqrt((gap * gap).sum(-1))


class _Lanes:
    """Every lane of a network in its graph order, with its index and the bounds above."""

    def __init__(self, network: RoadNetwork) -> None:
        self.index, self.lanes = [], []
        for _from, to_dict in network.graph.items():
            for _to, lanes in to_dict.items():
                for _id, lane in enumerate(lanes):
                    self.index.append((_from, _to, _id))
                    self.lanes.append(lane)
        self.exact = all(type(lane) in (StraightLane, CircularLane) for lane in self.lanes)
        boxes = [_box(lane) for lane in self.lanes] if self.exact else []
        self.lo = np.array([b[0] for b in boxes]).reshape(-1, 2)
        self.hi = np.array([b[1] for b in boxes]).reshape(-1, 2)
        self.position_of = {id(lane): k for k, lane in enumerate(self.lanes)}
        vl = AbstractLane.VEHICLE_LENGTH
        # on_lane(margin=1) => within this of the centre line (see the module's docstring)
        self.reach = np.array([lane.width / 2 + 1 + vl * (1 + (lane.width / 2 + 1) / b[2]) + 0.5
                               for lane, b in zip(self.lanes, boxes)])
        self.size = len(self.lanes)


def _lanes_of(network: RoadNetwork) -> _Lanes:
    """The network's lanes and bounds, built on first use (``FastRoadNetwork.add_lane`` drops them)."""
    cache = network.__dict__.get("_uarl_lanes")
    if cache is None:
        cache = network.__dict__["_uarl_lanes"] = _Lanes(network)
    return cache


class FastRoadNetwork(RoadNetwork):
    """highway-env's ``RoadNetwork`` with an exact, pruned ``get_closest_lane_index`` (the lanes' bounds are
    built on first use and dropped by ``add_lane``; highway-env changes a network only through it)."""

    def add_lane(self, _from: str, _to: str, lane) -> None:
        self.__dict__.pop("_uarl_lanes", None)
        RoadNetwork.add_lane(self, _from, _to, lane)

    def get_closest_lane_index(self, position: np.ndarray, heading: float | None = None):
        L = _lanes_of(self)
        if not L.exact or L.size == 0:
            return RoadNetwork.get_closest_lane_index(self, position, heading)
        bound = _box_distance(position, L.lo, L.hi)
        best_d, best_k = math.inf, -1
        for k in np.argsort(bound, kind="stable"):
            if bound[k] - _SLACK > best_d:
                break
            d = L.lanes[k].distance_with_heading(position, heading)
            if d != d:  # NaN: let highway-env decide, as it would
                return RoadNetwork.get_closest_lane_index(self, position, heading)
            if d < best_d or (d == best_d and k < best_k):
                best_d, best_k = d, int(k)
        return L.index[best_k]


class FastRoad(Road):
    """highway-env's ``Road`` with an exact, pruned ``neighbour_vehicles`` (the code of highway-env
    1.12's, MIT licence, with the vehicles that cannot be on a searched lane skipped)."""

    def neighbour_vehicles(self, vehicle, lane_index=None):
        lane_index = lane_index or vehicle.lane_index
        if not lane_index:
            return None, None
        lane = self.network.get_lane(lane_index)
        s = lane.local_coordinates(vehicle.position)[0]
        s_front = s_rear = None
        v_front = v_rear = None

        lanes_offsets = [(lane, 0)]
        if self.neighbour_vehicles_connected_lanes:
            _from, _to, _id = lane_index
            for next_lanes in self.network.graph.get(_to, {}).values():
                if _id < len(next_lanes):
                    lanes_offsets.append((next_lanes[_id], lane.length))
                elif next_lanes:
                    lanes_offsets.append((next_lanes[0], lane.length))
            for to_dict in self.network.graph.values():
                if _from in to_dict:
                    prev_lanes = to_dict[_from]
                    if _id < len(prev_lanes):
                        prev_lane = prev_lanes[_id]
                    elif prev_lanes:
                        prev_lane = prev_lanes[0]
                    else:
                        continue
                    lanes_offsets.append((prev_lane, -prev_lane.length))

        L = _lanes_of(self.network)
        ks = [L.position_of.get(id(ln)) for ln, _ in lanes_offsets]
        if not L.exact or any(k is None for k in ks):
            return Road.neighbour_vehicles(self, vehicle, lane_index)
        others = [v for v in self.vehicles + self.objects if v is not vehicle and not isinstance(v, Landmark)]
        if not others:
            return None, None
        near = _box_distance(np.array([v.position for v in others], dtype=float), L.lo[ks], L.hi[ks]) <= L.reach[ks]
        for v, row in zip(others, near):
            for (search_lane, offset), ok in zip(lanes_offsets, row):
                if not ok:  # farther than any position on_lane(margin=1) can be: the original's `continue`
                    continue
                s_v, lat_v = search_lane.local_coordinates(v.position)
                if not search_lane.on_lane(v.position, s_v, lat_v, margin=1):
                    continue
                s_v += offset
                if s <= s_v and (s_front is None or s_v <= s_front):
                    s_front = s_v
                    v_front = v
                if s_v < s and (s_rear is None or s_v > s_rear):
                    s_rear = s_v
                    v_rear = v
                break
        return v_front, v_rear


def install(road: Road) -> Road:
    """Give a road built by highway-env's map builders the exact, pruned searches (in place)."""
    if type(road) is Road:
        road.__class__ = FastRoad
    if type(road.network) is RoadNetwork:
        road.network.__class__ = FastRoadNetwork
    return road
