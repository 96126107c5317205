"""Affordances: the few road and object quantities a driver needs, labelled by the simulator for free.

Direct perception (Chen et al. 2015, DeepDriving; Sauer et al. 2018, Conditional Affordance
Learning): instead of handing raw pixels to the controller, a network reads a handful of
quantities from the camera frame and the controller acts on those. The simulator knows every
one of them exactly, so they are free labels for a supervised perception network
(``uarl.perception``), and, read straight from the simulator, they are the *privileged*
observation of the reference agent that bounds what perception can give (``algo.encoder:
privileged``: a reference, never a study condition).

``affordances(env)`` returns ``NAMES`` as one float32 vector, each quantity divided by its
``SCALE`` (so that every entry is of order 1 for an MLP):

* ``lateral_offset`` (m, + to the right of the lane centre), ``heading_error`` (rad, ego heading
  minus the lane's heading where the ego is);
* ``room_left`` / ``room_right`` (m from the ego's centre to the road's left / right edge across
  every lane of its road segment; negative once past the edge);
* ``heading_5`` ... ``heading_30``: the lane's heading that many metres ahead along the road,
  relative to the ego's heading (rad): the curve coming up;
* ``gap`` (m, bumper to bumper, to the nearest object in the ego's path, clipped at ``GAP_CLIP``),
  ``closing`` (m/s, the ego's speed minus that object's along the ego's heading; 0 with nothing
  in the path), ``inv_ttc`` (1/s, closing / gap, clipped to [0, ``INV_TTC_CLIP``]);
* ``objN_present``, ``objN_forward``, ``objN_lateral``, ``objN_closing`` for the N = 1..3
  nearest vehicles or parked cars ahead within the camera's view (by forward distance; an absent
  one reads 0, ``AHEAD_M``, 0, 0).

Every quantity is one the camera shows (or, for closing speeds, the camera and the speedometer
together); ``uarl.perception`` learns to read them, the agent that uses it never sees these values.

Three sets (``SETS``; a study names one with ``perception.affordances``):

* ``ego`` (above; every record before the lane-frame set): objects in the **ego's frame**. On a bend
  a car 20 m ahead in the ego's own lane stands about d^2 / 2R = 10 m (R = 20 m) to the side of the
  straight line ahead, so the set cannot say which lane a parked car is in, and the straight
  "path" leaves the lane in every curve.
* ``lane``: objects in the **lane's frame**. The road entries are the same; ``gap``, ``closing`` and
  ``inv_ttc`` come from the nearest object *in the ego's lane along the lane* (its centre within
  half the lane's width of the ego lane's centre line), and ``objN_present``, ``objN_along`` (m,
  arc length along the ego's lane from the ego to the object, across segments; negative behind),
  ``objN_offset`` (m, the object's lateral offset from the ego lane's centre: ~0 in the ego's lane,
  about one lane width in the next), ``objN_closing`` (m/s, the ego's speed along the road minus
  the object's) for the N = 1..3 objects nearest along the road from ``BEHIND_M`` behind to
  ``AHEAD_M`` ahead (the camera shows both). Absent: 0, ``AHEAD_M``, 0, 0.
* ``lane_view``: ``lane`` with only what the frame shows (``raw_lane_view``): the in-lane gap and
  its closing speed from objects within the camera's ``AHEAD_M`` (``lane`` looks 40 m ahead, so
  its ``closing`` and ``inv_ttc`` answer to cars out of the frame: the perception network reads
  them at R^2 below 0), and ``objN_ahead`` (as ``objN_along``) for the objects from alongside
  (``ALONGSIDE_M`` behind) to ``AHEAD_M``, in the order they stand along the road.
"""

from __future__ import annotations

import math

import numpy as np

AHEADS = (5.0, 10.0, 20.0, 30.0)
"""[m] where the lane's heading ahead is read."""
N_OBJECTS = 3
AHEAD_M = 28.0
"""[m] the camera's reach ahead of the ego (40 m view, ego at 70% of the height)."""
SIDE_M = 20.0
"""[m] the camera's half width."""
GAP_CLIP = 30.0
INV_TTC_CLIP = 2.0

ROAD = ("lateral_offset", "heading_error", "room_left", "room_right", *(f"heading_{int(d)}" for d in AHEADS))
PATH = ("gap", "closing", "inv_ttc")
OBJECT_FIELDS = ("present", "forward", "lateral", "closing")
OBJECTS = tuple(f"obj{k}_{f}" for k in range(1, N_OBJECTS + 1) for f in OBJECT_FIELDS)
NAMES = ROAD + PATH + OBJECTS
"""The affordance vector's entries, in order."""

_SCALE = {"lateral_offset": 2.0, "heading_error": 0.5, "room_left": 5.0, "room_right": 5.0, "gap": GAP_CLIP,
          "closing": 10.0, "inv_ttc": 1.0, **{f"heading_{int(d)}": 0.5 for d in AHEADS}}
for _k in range(1, N_OBJECTS + 1):
    _SCALE.update({f"obj{_k}_present": 1.0, f"obj{_k}_forward": AHEAD_M, f"obj{_k}_lateral": 10.0, f"obj{_k}_closing": 10.0})
SCALE = np.array([_SCALE[n] for n in NAMES], dtype=np.float32)
"""Each entry's unit of the vector (its value in SI units / SCALE)."""
EVENTS = tuple(f"obj{k}_present" for k in range(1, N_OBJECTS + 1))
"""The binary entries (scored by AUROC, not R^2)."""


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _headings_ahead(network, index, lane, s: float) -> list[float]:
    out = []
    for d in AHEADS:
        idx, ln, pos, left = index, lane, s, d
        for _ in range(20):  # a road segment is never shorter than ~1 m: bounded walk
            if pos + left <= ln.length:
                break
            left -= max(ln.length - pos, 0.0)
            idx = network.next_lane(idx, position=ln.position(ln.length, 0.0))
            ln, pos = network.get_lane(idx), 0.0
        out.append(ln.heading_at(pos + left))
    return out


def _ego(env):
    """The ego of ``env`` (a ``TownEnv`` or a wrapper of one), its road, the road's network, its lane and lane index."""
    town = env.unwrapped
    ego = town.vehicle
    return ego, town.road, town.road.network, ego.lane, ego.lane_index


def raw(env) -> dict[str, float]:
    """The affordances of the ego of ``env`` (a ``uarl.scenario.sim.TownEnv`` or a wrapper of one) in SI units."""
    ego, road, network, lane, index = _ego(env)
    s, lat = lane.local_coordinates(ego.position)
    out = {"lateral_offset": float(lat), "heading_error": _wrap(ego.heading - lane.heading_at(s))}
    left, right = -math.inf, -math.inf
    for other in network.graph[index[0]][index[1]]:  # the lanes of the ego's road segment, side by side
        o_lat = other.local_coordinates(ego.position)[1]
        w = other.width_at(0) / 2
        left, right = max(left, o_lat + w), max(right, w - o_lat)
    out["room_left"], out["room_right"] = float(left), float(right)
    for d, h in zip(AHEADS, _headings_ahead(network, index, lane, s)):
        out[f"heading_{int(d)}"] = _wrap(h - ego.heading)
    c, sn = math.cos(ego.heading), math.sin(ego.heading)
    path_gap, path_closing, ahead = math.inf, 0.0, []
    for o in list(road.vehicles) + list(road.objects):
        if o is ego:
            continue
        d = o.position - ego.position
        forward, lateral = d[0] * c + d[1] * sn, -d[0] * sn + d[1] * c
        closing = float(ego.speed) - float(getattr(o, "speed", 0.0)) * math.cos(getattr(o, "heading", 0.0) - ego.heading)
        if forward > 0 and abs(lateral) <= env.unwrapped.PATH_HALF_WIDTH and forward < 100.0:
            g = max(forward - (ego.LENGTH + getattr(o, "LENGTH", 4.5)) / 2, 0.0)
            if g < path_gap:
                path_gap, path_closing = g, closing
        if 0 < forward <= AHEAD_M and abs(lateral) <= SIDE_M:
            ahead.append((forward, lateral, closing))
    gap = min(path_gap, GAP_CLIP)
    out["gap"] = float(gap)
    out["closing"] = float(path_closing) if math.isfinite(path_gap) else 0.0
    out["inv_ttc"] = float(np.clip(out["closing"] / max(path_gap, 0.1), 0.0, INV_TTC_CLIP)) if math.isfinite(path_gap) else 0.0
    ahead.sort()
    for k in range(1, N_OBJECTS + 1):
        f, la, cl = ahead[k - 1] if k <= len(ahead) else (AHEAD_M, 0.0, 0.0)
        out.update({f"obj{k}_present": float(k <= len(ahead)), f"obj{k}_forward": float(f),
                    f"obj{k}_lateral": float(la), f"obj{k}_closing": float(cl)})
    return out


# --------------------------------------------------------------------------------------
# The lane-frame set
# --------------------------------------------------------------------------------------
BEHIND_M = 6.0
"""[m] how far behind the ego (along its lane) the lane-frame set still lists an object (the camera shows 12 m)."""
LANE_FIELDS = ("present", "along", "offset", "closing")
LANE_OBJECTS = tuple(f"obj{k}_{f}" for k in range(1, N_OBJECTS + 1) for f in LANE_FIELDS)
LANE_NAMES = ROAD + PATH + LANE_OBJECTS


def _lane_scale(names: tuple[str, ...], distance: str) -> np.ndarray:
    """The scales of a lane-frame set: the road's and the path's as ``SCALE``'s, the objects' distance field
    ``distance`` in units of ``AHEAD_M``, their offset of 5 m, their closing speed of 10 m/s."""
    scale = {**{n: _SCALE[n] for n in ROAD + PATH}}
    for k in range(1, N_OBJECTS + 1):
        scale.update({f"obj{k}_present": 1.0, f"obj{k}_{distance}": AHEAD_M, f"obj{k}_offset": 5.0, f"obj{k}_closing": 10.0})
    return np.array([scale[n] for n in names], dtype=np.float32)


LANE_SCALE = _lane_scale(LANE_NAMES, "along")


def route(network, index, lane, s: float, ahead: float) -> list[tuple[object, float]]:
    """The ego's lane and the lanes it leads to, to ``ahead`` metres past ``s``: (lane, arc length from the ego
    to the lane's start) each (the first one's is ``-s``). The next lane is highway-env's ``next_lane`` (the same
    lane index on the next segment where it exists)."""
    out, start, idx, ln = [], -float(s), index, lane
    for _ in range(20):  # a road segment is never shorter than ~1 m and ``ahead`` is tens of m: bounded walk
        out.append((ln, start))
        start += ln.length
        if start >= ahead:
            break
        idx = network.next_lane(idx, position=ln.position(ln.length, 0.0))
        ln = network.get_lane(idx)
    return out


def along_lane(lanes: list[tuple[object, float]], position, behind: float = BEHIND_M) -> tuple[float, float, object, float] | None:
    """Where ``position`` stands in the frame of the route ``lanes`` (``route``): (arc length from the ego along
    the route, lateral offset from the route's centre line, the lane it projects onto, its longitudinal coordinate
    there), taking the segment it is laterally nearest to among those whose extent it projects into; None if it
    projects into none of them (or stands more than ``SIDE_M`` to the side)."""
    best = None
    for i, (ln, start) in enumerate(lanes):
        so, ro = ln.local_coordinates(position)
        lo = -behind - start if i == 0 else 0.0  # the first lane extends backwards past its start (behind the ego)
        if lo <= so <= ln.length and abs(ro) <= SIDE_M and (best is None or abs(ro) < abs(best[1])):
            best = (start + so, float(ro), ln, so)
    return best


def _lane_frame(env, *, behind: float, path_reach: float, route_ahead: float, distance: str, road_order: bool) -> dict[str, float]:
    """A lane-frame set in SI units: the road entries, the in-lane path from the nearest object in the ego's lane up
    to ``path_reach`` ahead along it, and the ``N_OBJECTS`` objects from ``behind`` behind to ``AHEAD_M`` ahead
    (field ``objN_<distance>``), nearest by |distance| first or, ``road_order``, in the order they stand."""
    ego, road, network, lane, index = _ego(env)
    base = raw_road(env)
    s, _ = lane.local_coordinates(ego.position)
    lanes = route(network, index, lane, s, route_ahead)
    half = lane.width_at(s) / 2
    ego_along = float(ego.speed) * math.cos(ego.heading - lane.heading_at(s))
    path_gap, path_closing, near = math.inf, 0.0, []
    for o in list(road.vehicles) + list(road.objects):
        if o is ego:
            continue
        where = along_lane(lanes, o.position, behind=behind)
        if where is None:
            continue
        d, off, ln, so = where
        closing = ego_along - float(getattr(o, "speed", 0.0)) * math.cos(getattr(o, "heading", 0.0) - ln.heading_at(so))
        if 0 < d <= path_reach and abs(off) <= half:
            g = max(d - (ego.LENGTH + getattr(o, "LENGTH", 4.5)) / 2, 0.0)
            if g < path_gap:
                path_gap, path_closing = g, closing
        if -behind <= d <= AHEAD_M:
            near.append((d if road_order else abs(d), d, off, closing))
    out = dict(base)
    out["gap"] = float(min(path_gap, GAP_CLIP))
    out["closing"] = float(path_closing) if math.isfinite(path_gap) else 0.0
    out["inv_ttc"] = float(np.clip(out["closing"] / max(path_gap, 0.1), 0.0, INV_TTC_CLIP)) if math.isfinite(path_gap) else 0.0
    near.sort()
    for k in range(1, N_OBJECTS + 1):
        _, d, off, cl = near[k - 1] if k <= len(near) else (0.0, AHEAD_M, 0.0, 0.0)
        out.update({f"obj{k}_present": float(k <= len(near)), f"obj{k}_{distance}": float(d), f"obj{k}_offset": float(off),
                    f"obj{k}_closing": float(cl)})
    return out


def raw_lane(env) -> dict[str, float]:
    """The lane-frame affordances (``LANE_NAMES``) of the ego of ``env`` in SI units (the path to 40 m ahead)."""
    return _lane_frame(env, behind=BEHIND_M, path_reach=math.inf, route_ahead=max(AHEAD_M, GAP_CLIP) + 10.0,
                       distance="along", road_order=False)


# --------------------------------------------------------------------------------------
# The lane-frame set within the camera's view
# --------------------------------------------------------------------------------------
ALONGSIDE_M = 5.0
"""[m] how far behind the ego (along its lane) ``lane_view`` still lists an object: one car length, alongside."""
VIEW_FIELDS = ("present", "ahead", "offset", "closing")
VIEW_OBJECTS = tuple(f"obj{k}_{f}" for k in range(1, N_OBJECTS + 1) for f in VIEW_FIELDS)
VIEW_NAMES = ROAD + PATH + VIEW_OBJECTS
VIEW_SCALE = _lane_scale(VIEW_NAMES, "ahead")


def raw_lane_view(env) -> dict[str, float]:
    """The lane-frame affordances within the camera's view (``VIEW_NAMES``) of the ego of ``env`` in SI units.

    As ``raw_lane``, with what the camera cannot show left out: the in-lane ``gap``, ``closing`` and ``inv_ttc``
    come from the nearest object in the ego's lane whose centre is at most ``AHEAD_M`` ahead along it (``lane``
    takes it to 40 m, so its closing speed is set by cars the frame does not show); ``objN_*`` list the objects
    from ``ALONGSIDE_M`` behind (alongside) to ``AHEAD_M`` ahead in the order they stand along the road (signed,
    the rearmost first: ``lane`` sorts by |distance|, so a car behind and one ahead swap places as they pass
    equal distances)."""
    return _lane_frame(env, behind=ALONGSIDE_M, path_reach=AHEAD_M, route_ahead=AHEAD_M + 10.0, distance="ahead",
                       road_order=True)


# --------------------------------------------------------------------------------------
# The sets
# --------------------------------------------------------------------------------------
class AffordanceSet:
    """One set of affordances: its entries' names in order, their scales, its binary entries and how the simulator
    labels them (``raw``: SI units)."""

    def __init__(self, name: str, names: tuple[str, ...], scale: np.ndarray, raw, component: str) -> None:
        self.name, self.names, self.scale, self.raw, self.component = name, names, scale, raw, component
        self.events = tuple(n for n in names if n.endswith("_present"))

    def __call__(self, env) -> np.ndarray:
        """The scaled float32 vector of ``names`` for the ego of ``env``."""
        r = self.raw(env)
        return (np.array([r[n] for n in self.names], dtype=np.float64) / self.scale).astype(np.float32)

    def to_si(self, vectors: np.ndarray) -> np.ndarray:
        """Scaled vectors (..., len(names)) back to SI units."""
        return np.asarray(vectors, dtype=np.float64) * self.scale

    def __len__(self) -> int:
        return len(self.names)


def raw_road(env) -> dict[str, float]:
    """The road entries (``ROAD``) alone, in SI units (shared by both sets)."""
    r = raw(env)
    return {n: r[n] for n in ROAD}


SETS: dict[str, AffordanceSet] = {
    "ego": AffordanceSet("ego", NAMES, SCALE, raw, "affordances"),
    "lane": AffordanceSet("lane", LANE_NAMES, LANE_SCALE, raw_lane, "affordances.lane"),
    "lane_view": AffordanceSet("lane_view", VIEW_NAMES, VIEW_SCALE, raw_lane_view, "affordances.lane_view"),
}
"""The affordance sets by name (``perception.affordances``); ``ego`` is every record's before the lane-frame set."""
DEFAULT_SET = "ego"


def get(name: str = DEFAULT_SET) -> AffordanceSet:
    if name not in SETS:
        raise ValueError(f"perception.affordances={name!r} is not an affordance set; allowed: {sorted(SETS)}")
    return SETS[name]


def affordances(env, kind: str = DEFAULT_SET) -> np.ndarray:
    """The scaled float32 vector of set ``kind``'s names (``ego``: ``NAMES``)."""
    return get(kind)(env)


def to_si(vectors: np.ndarray, kind: str = DEFAULT_SET) -> np.ndarray:
    """Scaled vectors (..., len(names)) of set ``kind`` back to SI units."""
    return get(kind).to_si(vectors)
