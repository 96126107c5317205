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


def raw(env) -> dict[str, float]:
    """The affordances of the ego of ``env`` (a ``uarl.scenario.sim.TownEnv`` or a wrapper of one) in SI units."""
    town = env.unwrapped
    ego, road = town.vehicle, town.road
    network = road.network
    lane, index = ego.lane, ego.lane_index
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
        if forward > 0 and abs(lateral) <= town.PATH_HALF_WIDTH and forward < 100.0:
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


def affordances(env) -> np.ndarray:
    """``raw(env)`` as the scaled float32 vector of ``NAMES``."""
    r = raw(env)
    return (np.array([r[n] for n in NAMES], dtype=np.float64) / SCALE).astype(np.float32)


def to_si(vectors: np.ndarray) -> np.ndarray:
    """Scaled vectors (..., len(NAMES)) back to SI units."""
    return np.asarray(vectors, dtype=np.float64) * SCALE
