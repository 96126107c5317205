"""The paper's numbers, in one place (``../shared/paper``; every comparison with the paper reads them here)."""

TABLE1 = {(0.2, 10): {"NLL": 7085.3, "MSE": 0.160, "L1": 0.307},
          (0.3, 20): {"NLL": 516.83, "MSE": 0.235, "L1": 0.373},
          (0.4, 20): {"NLL": 190.6, "MSE": 0.327, "L1": 0.440}}
"""Table I: MC dropout (p, N) -> NLL, MSE, L1 on the evaluation data."""

IL = {"val": {"MSE": 0.06, "RMSE": 0.245}, "eval": {"MSE": 0.1596, "RMSE": 0.399}}
"""§IV-A: the IL network's validation (~0.06) and evaluation errors."""

HEADLINE = {"baseline": 2.092, "aware": 1.932, "change": -0.0764}
"""Fig. 4 / abstract: mean collision speed during training (m/s), baseline -> uncertainty-aware: -7.64%."""

COLLISION_SPEED_BINS = {"high": (3.0, 5.0), "low": (0.0, 2.0)}
"""Fig. 4's reading: fewer collisions at 3-5 m/s, more at 0-2 m/s."""
