"""The driving scenario: town-speed ring roads in highway-env with an ego-centric camera.

The paper drove in CARLA Towns 01-05. Here each "town" is a highway-env road network
with curves (the three racetrack layouts of highway-env), IDM/MOBIL traffic and parked
cars (static obstacles) that block a lane. The ego is controlled with a continuous
``[throttle/brake, steering]`` action in [-1, 1] and observes

* ``image``: an RGB bird's-eye camera (uint8, C x H x W) that moves and rotates with the
  ego, so the road ahead always points up in the image;
* ``speed``: the ego speed in m/s (float32, shape (1,)).

The environment follows highway-env's style (``default_config``, ``_make_road``,
``_make_vehicles``, ``_reward``) and is registered with gymnasium as ``uarl/Town-v0``.

Rendering does not go through highway-env's ``EnvViewer``: that viewer silently disables
itself (all-black frames) when ``SDL_VIDEODRIVER=dummy`` is set. The camera below draws
with ``pygame.draw`` on an off-screen ``pygame.Surface``, which needs no display at all,
so frames are real whatever the video driver.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import pygame
from gymnasium import spaces
from highway_env import utils
from highway_env.envs.common.abstract import AbstractEnv
from highway_env.envs.common.action import ContinuousAction
from highway_env.envs.common.observation import ObservationType
from highway_env.envs.racetrack_env import (
    RacetrackEnv,
    RacetrackEnvLarge,
    RacetrackEnvOval,
)
from highway_env.road.lane import CircularLane, LineType
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import Obstacle

from uarl.scenario import fastroad  # noqa: E402
from uarl.scenario import ENV_ID, MAP_NAMES, MIN_IMAGE_SIZE, SCENARIO, register  # noqa: E402,F401

# name -> (road builder, description). The builders are highway-env's own racetrack roads.
MAPS: dict[str, tuple[object, str]] = {
    "track": (RacetrackEnv._make_road, "2-lane circuit, 8 curves of radius 15-25 m"),
    "large": (RacetrackEnvLarge._make_road, "3-lane circuit, long straights, 7 curves"),
    "oval": (RacetrackEnvOval._make_road, "3-lane oval, two 180-degree bends"),
}
DEFAULT_MAPS = ("track", "large", "oval")
DEFAULT_HELDOUT_MAP = "large"
assert tuple(MAPS) == MAP_NAMES, "uarl.scenario.MAP_NAMES must name uarl.scenario.sim.MAPS"

_POSITIVE = ("duration", "max_distance", "speed_limit", "obstacle_min_gap", "waypoint_spacing", "waypoint_tolerance",
             "camera_view_m")
_COUNTS = ("other_vehicles", "obstacles")
_FREQUENCIES = ("simulation_frequency", "policy_frequency")


def check_config(config: dict, defaults: dict) -> None:
    """The environment's configuration: known keys only, finite positive lengths and times, counts >= 0."""
    unknown = sorted(set(config) - set(defaults))
    if unknown:
        raise ValueError(f"{ENV_ID} config: unknown key(s) {unknown}; scenario keys: {sorted(SCENARIO)} "
                         f"(all: {sorted(defaults)})")

    def number(k, v):
        return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_)) and math.isfinite(v)

    for k in _POSITIVE:
        if not (number(k, config[k]) and config[k] > 0):
            raise ValueError(f"{ENV_ID} config: {k}={config[k]!r}: must be a finite number > 0")
    for k in _COUNTS + _FREQUENCIES:
        v = config[k]
        if not (isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_)) and v >= (1 if k in _FREQUENCIES else 0)):
            raise ValueError(f"{ENV_ID} config: {k}={v!r}: must be an integer >= {1 if k in _FREQUENCIES else 0}")
    lo_hi = config["initial_speed"]
    if not (len(lo_hi) == 2 and all(number("initial_speed", x) and x >= 0 for x in lo_hi) and lo_hi[0] <= lo_hi[1]):
        raise ValueError(f"{ENV_ID} config: initial_speed={lo_hi!r}: must be [low, high], finite, 0 <= low <= high")
    if not (number("off_road_margin", config["off_road_margin"]) and config["off_road_margin"] >= 0):
        raise ValueError(f"{ENV_ID} config: off_road_margin={config['off_road_margin']!r}: must be a finite number >= 0")

STEERING_RANGE = ContinuousAction.STEERING_RANGE  # rad, mapped from action[1] in [-1, 1]
ACCELERATION_RANGE = ContinuousAction.ACCELERATION_RANGE  # m/s^2, from action[0]


def check_map(name: str, parameter: str = "map") -> str:
    """Return ``name`` if it is a known map, else raise naming the allowed values."""
    if name not in MAPS:
        raise ValueError(f"{parameter}={name!r} is not a known map; allowed: {sorted(MAPS)}")
    return name


def check_image_size(size: int, parameter: str = "image_size") -> int:
    if not isinstance(size, (int, np.integer)) or size < MIN_IMAGE_SIZE:
        raise ValueError(f"{parameter}={size!r}: must be an integer >= {MIN_IMAGE_SIZE} px")
    return int(size)


class EgoVehicle(IDMVehicle):
    """The ego car.

    It is an ``IDMVehicle`` (the maintainers' recommended pattern for an expert ego) so that
    it carries the IDM/MOBIL state (target lane, lane-change timer), but it never drives
    itself: ``act()`` only stores the command it is given, like a plain ``Vehicle``.
    ``expert_command()`` asks IDM/MOBIL what it would do, without applying it; the expert
    then sends that command through the environment's action space, so the recorded action
    is exactly the applied one.
    """

    # Gentler lateral gains than highway-env's defaults (TAU_HEADING 0.2 s, TAU_LATERAL
    # 0.6 s): the command is held for a whole policy step (0.2 s at 5 Hz), and with the
    # default gains a lane change overshoots at full lock and can leave the road.
    MAX_SPEED = 12.5  # [m/s] town speeds: the engine cannot push the ego far past the 10 m/s limit
    MIN_SPEED = 0.0  # [m/s] the action is throttle/brake: braking stops the car, it never reverses
    TAU_HEADING = 0.5
    TAU_LATERAL = 1.5
    KP_HEADING = 1 / TAU_HEADING
    KP_LATERAL = 1 / TAU_LATERAL

    def lane_distance_to(self, other, lane=None) -> float:
        """Gap to ``other`` along the road, also when it stands on the next road segment.

        highway-env projects ``other`` on the ego's current lane; for an arc that ends
        before ``other`` the projection is meaningless (IDM then does not brake for a
        parked car just past a bend). Off the current segment, use the Euclidean gap,
        signed by whether ``other`` is ahead.
        """
        lane = lane or self.lane
        if other is None:
            return np.nan
        if lane.on_lane(other.position, margin=1):
            return super().lane_distance_to(other, lane)
        gap = float(np.linalg.norm(other.position - self.position))
        return gap if self.front_distance_to(other) >= 0 else -gap

    def step(self, dt: float) -> None:
        # Braking brings the car to a stop within the integration step, not past it.
        if not self.crashed and self.speed + self.action["acceleration"] * dt < self.MIN_SPEED:
            self.action["acceleration"] = (self.MIN_SPEED - self.speed) / dt
        super().step(dt)

    def act(self, action: dict | str | None = None) -> None:
        if isinstance(action, dict):
            Vehicle.act(self, action)

    def expert_command(self) -> dict[str, float]:
        """IDM (longitudinal) + MOBIL (lane change) + pursuit steering, in SI units."""
        stored = dict(self.action)
        IDMVehicle.act(self)  # computes the command and stores it in self.action
        command = dict(self.action)
        self.action = stored
        if self.crashed:
            command = {"steering": 0.0, "acceleration": 0.0}
        return {"steering": float(command["steering"]), "acceleration": float(command["acceleration"])}


class ParkedCar(Obstacle):
    """A static, car-sized obstacle standing in a lane."""

    LENGTH = 4.5
    WIDTH = 2.0


# --------------------------------------------------------------------------------------
# Camera
# --------------------------------------------------------------------------------------
GRASS = (48, 102, 52)
ASPHALT = (96, 96, 96)
MARKING = (235, 235, 235)
EGO_COLOR = (60, 220, 80)
TRAFFIC_COLOR = (60, 120, 230)
PARKED_COLOR = (235, 140, 30)
# A crashed vehicle is drawn like any other of its kind: a crash colour would never appear in
# the demonstrations and would leak the collision flag into the observation.


def _lane_points(lane, lateral: float, step: float = 1.5) -> np.ndarray:
    n = 2 if not isinstance(lane, CircularLane) else max(2, int(math.ceil(lane.length / step)) + 1)
    s = np.linspace(0.0, lane.length, n)
    return np.array([lane.position(si, lateral) for si in s])


def _dashes(lane, lateral: float, period: float = 6.0, length: float = 3.0) -> list[np.ndarray]:
    out = []
    for s0 in np.arange(0.0, lane.length, period):
        s1 = min(s0 + length, lane.length)
        out.append(np.array([lane.position(s0, lateral), lane.position(s1, lateral)]))
    return out


@dataclass
class _RoadGeometry:
    """World-frame shapes of one road network, built once per road.

    All points are stacked in one array so that a frame transforms them in one go;
    ``slices[k]`` are the (start, stop) rows of the shapes of kind k.
    """

    points: np.ndarray  # (n, 2) every vertex of every shape
    kinds: list[str]  # "surface" | "line" | "dash", one per shape
    bounds: list[tuple[int, int]]  # rows of each shape in ``points``
    centres: np.ndarray  # (shapes, 2) bounding-circle centres
    radii: np.ndarray  # (shapes,)

    @classmethod
    def of(cls, road) -> "_RoadGeometry":
        shapes: list[tuple[str, np.ndarray]] = []
        for lane in road.network.lanes_list():
            w = lane.width_at(0) / 2
            left, right = _lane_points(lane, -w), _lane_points(lane, w)
            shapes.append(("surface", np.vstack([left, right[::-1]])))
        for lane in road.network.lanes_list():  # markings drawn over every asphalt polygon
            w = lane.width_at(0) / 2
            for side, lat in ((0, -w), (1, w)):
                kind = lane.line_types[side]
                if kind in (LineType.CONTINUOUS, LineType.CONTINUOUS_LINE):
                    shapes.append(("line", _lane_points(lane, lat)))
                elif kind == LineType.STRIPED:
                    shapes.extend(("dash", d) for d in _dashes(lane, lat))
        bounds, start = [], 0
        for _, pts in shapes:
            bounds.append((start, start + len(pts)))
            start += len(pts)
        centres = np.array([pts.mean(axis=0) for _, pts in shapes])
        radii = np.array([np.max(np.linalg.norm(pts - c, axis=1)) for (_, pts), c in zip(shapes, centres)])
        return cls(np.vstack([p for _, p in shapes]), [k for k, _ in shapes], bounds, centres, radii)


class EgoCamera:
    """A bird's-eye RGB camera fixed to the ego car and rotated with it.

    The ego sits horizontally centred at ``ego_row`` (fraction of the height from the
    top) and faces up; ``view_m`` metres of road span the image width. Placing the ego
    below the centre shows more of the road ahead than behind (at the default 0.7 and
    40 m: 28 m ahead, 2.8 s at the 10 m/s limit), which is where obstacles matter.
    """

    def __init__(self, size: int, view_m: float, ego_row: float) -> None:
        self.size = check_image_size(size)
        if not (0.0 < ego_row < 1.0) or view_m <= 0:
            raise ValueError(f"camera_ego_row={ego_row} must be in (0, 1) and camera_view_m={view_m} > 0")
        self.scale = size / float(view_m)  # px per metre
        self.ego_row = float(ego_row)
        self.surface = pygame.Surface((size, size))
        self._geometry: _RoadGeometry | None = None
        self._geometry_road = None
        self._reach = math.hypot(size, size) / self.scale  # metres from ego to a far corner

    def _to_pixels(self, points: np.ndarray, origin: np.ndarray, c: float, s: float) -> np.ndarray:
        d = points - origin
        forward = d[:, 0] * c + d[:, 1] * s
        right = -d[:, 0] * s + d[:, 1] * c
        return np.stack([self.size / 2 + right * self.scale, self.size * self.ego_row - forward * self.scale], axis=1)

    def render(self, road, ego) -> np.ndarray:
        if self._geometry_road is not road:
            self._geometry, self._geometry_road = _RoadGeometry.of(road), road
        geo = self._geometry
        origin, c, s = ego.position, math.cos(ego.heading), math.sin(ego.heading)
        surf = self.surface
        surf.fill(GRASS)
        near = np.flatnonzero(np.linalg.norm(geo.centres - origin, axis=1) < geo.radii + self._reach)
        if len(near):
            # only the vertices of the shapes drawn are transformed (elementwise: the same pixels)
            rows = np.concatenate([np.arange(*geo.bounds[i]) for i in near])
            pix = self._to_pixels(geo.points[rows], origin, c, s).tolist()
            start = 0
            for i in near:
                a, b = geo.bounds[i]
                a, b, start = start, start + (b - a), start + (b - a)
                kind = geo.kinds[i]
                if kind == "surface":
                    pygame.draw.polygon(surf, ASPHALT, pix[a:b])
                elif kind == "line":
                    pygame.draw.lines(surf, MARKING, False, pix[a:b], 1)
                else:
                    pygame.draw.line(surf, MARKING, pix[a], pix[a + 1], 1)
        for obj in list(road.objects) + list(road.vehicles):
            if np.abs(obj.position - origin).max() > self._reach:
                continue
            if obj is ego:
                color = EGO_COLOR
            elif isinstance(obj, Obstacle):
                color = PARKED_COLOR
            else:
                color = TRAFFIC_COLOR
            pygame.draw.polygon(surf, color, self._to_pixels(obj.polygon()[:4], origin, c, s).tolist())
        # (W, H, 3) -> (3, H, W)
        return np.ascontiguousarray(pygame.surfarray.array3d(surf).transpose(2, 1, 0))


class EgoCameraObservation(ObservationType):
    """``Dict(image=uint8 (3, H, W), speed=float32 (1,))``."""

    def __init__(self, env: "TownEnv") -> None:
        super().__init__(env)
        cfg = env.config
        self.camera = EgoCamera(cfg["image_size"], cfg["camera_view_m"], cfg["camera_ego_row"])

    def space(self) -> spaces.Space:
        n = self.camera.size
        return spaces.Dict(
            {
                "image": spaces.Box(0, 255, shape=(3, n, n), dtype=np.uint8),
                "speed": spaces.Box(0.0, 50.0, shape=(1,), dtype=np.float32),
            }
        )

    def observe(self) -> dict[str, np.ndarray]:
        ego = self.observer_vehicle
        speed = np.array([np.clip(ego.speed, 0.0, 50.0)], dtype=np.float32)
        return {"image": self.camera.render(self.env.road, ego), "speed": speed}


# --------------------------------------------------------------------------------------
# Environment
# --------------------------------------------------------------------------------------
class TownEnv(AbstractEnv):
    """Town-speed driving on a curved road network with traffic and parked cars.

    Episode ends (terminated) on a collision or when the ego leaves the road; it is
    truncated after ``duration`` seconds or ``max_distance`` metres along the road.

    ``info`` keys every step: ``speed`` (m/s), ``crashed``, ``off_road``, ``distance``
    (metres travelled along the road this episode), ``lateral_offset`` (m from the lane
    centre), ``waypoints`` (centre-of-road waypoints reached this step), ``impact_speed``
    (m/s at the collision, 0 otherwise), ``hit`` ("vehicle", "obstacle" or ""), ``map``,
    ``termination`` ("collision", "off_road", "time", "distance" or ""), and the ground truth of
    ``surroundings()``: ``gap`` and ``ttc`` to the nearest object ahead in the ego's path and
    ``others_in_view``.

    The base reward is the task reward of the paper: the number of waypoints (every
    ``waypoint_spacing`` m along the lane centre, reached within ``waypoint_tolerance`` m
    of it) passed this step. The risk-aware reward is a wrapper (``uarl.rl.reward``).
    """

    @classmethod
    def default_config(cls) -> dict:
        config = super().default_config()
        config.update(
            {
                "map": "track",
                "image_size": 64,
                "camera_view_m": 40.0,
                "camera_ego_row": 0.7,
                "action": {"type": "ContinuousAction", "longitudinal": True, "lateral": True},
                "simulation_frequency": 10,  # [Hz] 2 substeps per action: enough at town speeds
                "policy_frequency": 5,
                **SCENARIO,  # duration [s], max_distance [m], other_vehicles, obstacles, waypoint_tolerance [m]
                "speed_limit": 10.0,  # [m/s]
                # obstacle_min_gap [m]: between obstacles and from the ego's start (in SCENARIO)
                "initial_speed": [3.0, 6.0],
                "waypoint_spacing": 5.0,
                # highway-env's hand-written slanted segments leave ~0.1 m gaps between
                # adjacent lanes; a centre within this margin of a lane still counts as on-road
                "off_road_margin": 0.25,
                # highway-env keys used by the racetrack road builders
                "length": 100,
                "no_lanes": 3,
                "block_lane": False,
                "force_decision": False,
                "neighbour_vehicles_connected_lanes": True,
                # highway-env's closest-lane and neighbour searches, pruned exactly (uarl.scenario.fastroad):
                # the same results bit for bit, ~1.5x faster physics; False: highway-env's own (for the tests)
                "exact_search_shortcuts": True,
                "screen_width": 256,
                "screen_height": 256,
            }
        )
        return config

    # -- spaces -----------------------------------------------------------------------
    def define_spaces(self) -> None:
        check_config(self.config, self.default_config())
        check_map(self.config["map"])
        check_image_size(self.config["image_size"])
        from highway_env.envs.common.action import action_factory

        self.observation_type = EgoCameraObservation(self)
        self.action_type = action_factory(self, self.config["action"])
        self.observation_space = self.observation_type.space()
        self.action_space = self.action_type.space()

    # -- scene ------------------------------------------------------------------------
    def _reset(self) -> None:
        self._make_road()
        self._make_vehicles()
        self._distance = 0.0
        self._next_waypoint = self.config["waypoint_spacing"]
        self._waypoints_step = 0
        self._impact_speed = 0.0
        self._hit = ""

    def _make_road(self) -> None:
        builder, _ = MAPS[check_map(self.config["map"])]
        builder(self)  # highway-env's racetrack builders set self.road
        if self.config["exact_search_shortcuts"]:
            fastroad.install(self.road)  # the same lanes and neighbours, found faster (uarl.scenario.fastroad)
        for lane in self.road.network.lanes_list():
            lane.speed_limit = self.config["speed_limit"]

    def _free(self, position: np.ndarray, gap: float) -> bool:
        return all(
            np.linalg.norm(position - o.position) >= gap
            for o in list(self.road.vehicles) + list(self.road.objects)
        )

    def _make_vehicles(self) -> None:
        rng = self.np_random
        net = self.road.network
        lanes = net.lanes_dict()
        keys = sorted(lanes)
        # Ego on a random lane of a random road segment.
        key = keys[rng.integers(len(keys))]
        lane = lanes[key]
        s0 = rng.uniform(0, lane.length)
        lo, hi = self.config["initial_speed"]
        ego = EgoVehicle(self.road, lane.position(s0, 0), lane.heading_at(s0), rng.uniform(lo, hi))
        ego.target_lane_index = key
        ego.lane_index, ego.lane = key, lane
        ego.target_speed = self.config["speed_limit"]
        ego.timer = 0.0
        self.road.vehicles.append(ego)
        self.controlled_vehicles = [ego]
        gap = self.config["obstacle_min_gap"]
        # Parked cars standing in a lane.
        for _ in range(200):
            if len(self.road.objects) >= self.config["obstacles"]:
                break
            key = keys[rng.integers(len(keys))]
            lane = lanes[key]
            s = rng.uniform(0, lane.length)
            pos = lane.position(s, 0)
            if self._free(pos, gap):
                self.road.objects.append(ParkedCar(self.road, pos, lane.heading_at(s)))
        # IDM/MOBIL traffic.
        for _ in range(200):
            if len(self.road.vehicles) > self.config["other_vehicles"]:
                break
            key = keys[rng.integers(len(keys))]
            lane = lanes[key]
            s = rng.uniform(0, lane.length)
            pos = lane.position(s, 0)
            if self._free(pos, 15.0):
                v = IDMVehicle(self.road, pos, lane.heading_at(s), speed=rng.uniform(3.0, 7.0))
                v.target_lane_index = key
                v.target_speed = rng.uniform(6.0, 9.0)
                self.road.vehicles.append(v)

    # -- dynamics ---------------------------------------------------------------------
    def step(self, action):
        """One policy step; the action must be two finite numbers (a bad one fails before it acts)."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,) or not np.all(np.isfinite(a)):
            raise ValueError(f"action={action!r}: must be 2 finite numbers [throttle/brake, steering] in [-1, 1] "
                             f"(shape (2,)), got shape {a.shape}")
        return super().step(np.clip(a, -1.0, 1.0).astype(np.float32))

    def _simulate(self, action=None) -> None:
        """highway-env's loop, plus the distance along the road and the speed at impact."""
        frames = int(self.config["simulation_frequency"] // self.config["policy_frequency"])
        ego = self.vehicle
        self._waypoints_step = 0
        for frame in range(frames):
            if action is not None and frame == 0:
                self.action_type.act(action)
            was_crashed, speed_before = ego.crashed, ego.speed
            position, lane = ego.position.copy(), ego.lane
            self.road.act()
            self.road.step(1 / self.config["simulation_frequency"])
            self.steps += 1
            if ego.crashed and not was_crashed:
                self._impact_speed = abs(float(speed_before))
                self._hit = self._what_was_hit()
            # progress along the road: displacement projected on the lane direction
            h = lane.heading_at(lane.local_coordinates(position)[0])
            self._distance += float(np.dot(ego.position - position, (math.cos(h), math.sin(h))))
            if self._distance >= self._next_waypoint:
                lateral = abs(ego.lane.local_coordinates(ego.position)[1])
                while self._distance >= self._next_waypoint:
                    self._waypoints_step += int(lateral <= self.config["waypoint_tolerance"])
                    self._next_waypoint += self.config["waypoint_spacing"]
        self.enable_auto_render = False

    @property
    def on_road(self) -> bool:
        ego = self.vehicle
        return bool(ego.lane.on_lane(ego.position, margin=self.config["off_road_margin"]))

    def _nearest_other(self):
        ego = self.vehicle
        others = [o for o in list(self.road.vehicles) + list(self.road.objects) if o is not ego]
        return min(others, key=lambda o: np.linalg.norm(o.position - ego.position)) if others else None

    def _what_was_hit(self) -> str:
        nearest = self._nearest_other()
        if nearest is None:
            return ""
        return "obstacle" if isinstance(nearest, Obstacle) else "vehicle"


    NO_HIT = {"hit_forward": np.nan, "hit_lateral": np.nan, "hit_speed": np.nan, "hit_where": ""}
    """``hit_geometry`` where there is nothing to describe (no object near, or no collision)."""

    def hit_geometry(self) -> dict:
        """Where the object nearest the ego stands in the ego's frame (the one ``hit`` names, once the ego has
        crashed): ``hit_forward`` and ``hit_lateral`` (m, its centre; forward positive ahead, lateral to the
        right), ``hit_speed`` (its speed, m/s; 0 for a parked car), ``hit_where``: "ahead" when its centre is
        beyond the ego's front half (forward >= half the ego's length), "behind" beyond its rear half, else
        "alongside". Not part of ``info``: a diagnostic of how episodes end, read after the last step."""
        o, ego = self._nearest_other(), self.vehicle
        if o is None:
            return dict(self.NO_HIT)
        c, s = math.cos(ego.heading), math.sin(ego.heading)
        d = o.position - ego.position
        forward, lateral = float(d[0] * c + d[1] * s), float(-d[0] * s + d[1] * c)
        half = ego.LENGTH / 2
        where = "ahead" if forward >= half else ("behind" if forward <= -half else "alongside")
        return {"hit_forward": forward, "hit_lateral": lateral, "hit_speed": float(getattr(o, "speed", 0.0)),
                "hit_where": where}

    PATH_HALF_WIDTH = 2.0
    """[m] an object is 'in the ego's path' when its centre is this close to the ego's heading line."""

    def surroundings(self) -> dict[str, float]:
        """Ground truth the camera does not label: the nearest vehicle or parked car ahead in
        the ego's path (its bumper-to-bumper ``gap`` in m, ``inf`` if none within 100 m), the
        time to collision ``ttc`` with it at the current closing speed (s, ``inf`` if not
        closing), and ``others_in_view``, the other vehicles and parked cars inside the camera."""
        ego = self.vehicle
        c, s = math.cos(ego.heading), math.sin(ego.heading)
        view = self.config["camera_view_m"]
        ahead_m, behind_m = view * self.config["camera_ego_row"], view * (1 - self.config["camera_ego_row"])
        gap, ttc, in_view = math.inf, math.inf, 0
        for o in list(self.road.vehicles) + list(self.road.objects):
            if o is ego:
                continue
            d = o.position - ego.position
            forward, lateral = d[0] * c + d[1] * s, -d[0] * s + d[1] * c
            if -behind_m <= forward <= ahead_m and abs(lateral) <= view / 2:
                in_view += 1
            if forward > 0 and abs(lateral) <= self.PATH_HALF_WIDTH and forward < 100.0:
                g = max(forward - (ego.LENGTH + getattr(o, "LENGTH", 4.5)) / 2, 0.0)
                if g < gap:
                    other_speed = float(getattr(o, "speed", 0.0)) * math.cos(getattr(o, "heading", 0.0) - ego.heading)
                    closing = float(ego.speed) - other_speed
                    gap, ttc = g, (g / closing if closing > 1e-6 else math.inf)
        return {"gap": gap, "ttc": ttc, "others_in_view": in_view}

    def _reward(self, action) -> float:
        return float(self._waypoints_step)

    def _rewards(self, action) -> dict[str, float]:
        return {"task": float(self._waypoints_step)}

    def _termination(self) -> str:
        if self.vehicle.crashed:
            return "collision"
        if not self.on_road:
            return "off_road"
        if self._distance >= self.config["max_distance"]:
            return "distance"
        if self.time >= self.config["duration"]:
            return "time"
        return ""

    def _is_terminated(self) -> bool:
        return self._termination() in ("collision", "off_road")

    def _is_truncated(self) -> bool:
        return self._termination() in ("time", "distance")

    def _info(self, obs, action=None) -> dict:
        ego = self.vehicle
        return {
            "speed": float(ego.speed),
            "crashed": bool(ego.crashed),
            "off_road": bool(not self.on_road),
            "distance": float(self._distance),
            "lateral_offset": float(ego.lane.local_coordinates(ego.position)[1]),
            "waypoints": int(self._waypoints_step),
            "impact_speed": float(self._impact_speed),
            "hit": self._hit,
            "map": self.config["map"],
            "termination": self._termination(),
            **self.surroundings(),
        }

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return self.observation_type.observe()["image"].transpose(1, 2, 0).copy()


def pixels_of_others(images: np.ndarray) -> np.ndarray:
    """Pixels of other vehicles or parked cars in each camera frame ((B, 3, H, W) or (3, H, W))."""
    images = np.asarray(images)
    px = np.moveaxis(images, -3, -1)
    hit = np.all(px == TRAFFIC_COLOR, axis=-1) | np.all(px == PARKED_COLOR, axis=-1)
    return hit.sum(axis=(-2, -1))


def normalise_command(command: dict[str, float]) -> np.ndarray:
    """SI command -> the env's action in [-1, 1]: ``[throttle/brake, steering]``, clipped."""
    throttle = utils.lmap(command["acceleration"], ACCELERATION_RANGE, [-1, 1])
    steering = utils.lmap(command["steering"], STEERING_RANGE, [-1, 1])
    return np.clip(np.array([throttle, steering], dtype=np.float32), -1.0, 1.0)


def make_env(map_name: str = "track", image_size: int = 64, render_mode: str | None = None, **config) -> TownEnv:
    """Build the scenario through ``gymnasium.make`` (validated, with the env checker off)."""
    check_map(map_name)
    check_image_size(image_size)
    cfg = {"map": map_name, "image_size": image_size, **config}
    return gym.make(ENV_ID, config=cfg, render_mode=render_mode, disable_env_checker=True)


register()
