"""The RL algorithms (``algo.name``) as declarations: what each is and which ``algo`` options are its own.

One registry, declarations only (no torch, no stable-baselines3), like ``uarl.encoders``: the configuration asks
it which options an algorithm has (an option set for another algorithm is an error, and it stays out of that
run's identity), and ``uarl.rl.algos`` builds each agent by the same names. Options every algorithm has
(``gamma``, ``tau``, ``learning_rate``, ``buffer_size``, ...) are not listed; an option listed by several
algorithms is theirs alike.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Algorithm:
    name: str
    summary: str
    options: tuple[str, ...] = ()
    """``algo`` options of this algorithm (and of the others that list them) only."""
    explores_by_noise: bool = True
    """Exploration by added Gaussian noise (``algo.action_noise``); SAC explores by its own policy."""

    @property
    def component(self) -> str:
        """Its behaviour component (``uarl.behaviour``)."""
        return f"algo.{self.name}"


ALGORITHMS: dict[str, Algorithm] = {a.name: a for a in (
    Algorithm("ddpg", "the paper's: stable-baselines3's DDPG with the stabilisers and the demonstrations of uarl.rl.ddpg",
              options=("actor_warmup", "preact_l2", "demonstrations", "action_noise", "noise_correlation")),
    Algorithm("td3", "stable-baselines3's TD3 (twin critics, delayed policy, target smoothing)",
              options=("action_noise", "noise_correlation", "policy_delay", "target_policy_noise", "target_noise_clip")),
    Algorithm("sac", "stable-baselines3's SAC (a stochastic policy, entropy-regularised)", options=("ent_coef",),
              explores_by_noise=False),
)}
DEFAULT = "ddpg"


def get(name: str = DEFAULT) -> Algorithm:
    if name not in ALGORITHMS:
        raise ValueError(f"algo.name={name!r} is not an algorithm; allowed: {sorted(ALGORITHMS)}")
    return ALGORITHMS[name]


def options_of_some() -> dict[str, tuple[str, ...]]:
    """``algo`` option -> the algorithms that have it (those options not every algorithm has), in registry order."""
    out: dict[str, tuple[str, ...]] = {}
    for a in ALGORITHMS.values():
        for o in a.options:
            out[o] = out.get(o, ()) + (a.name,)
    return out
