"""Stage 1, imitation learning (paper §III-A, Table I): the ResNet18 with dropout after every block
(``model``), its Huber training and ensemble members (``train``), and MC dropout's mean and unbiased
variance with the Table I metrics (``uncertainty``). Notebooks 02 and 03."""

MC_P = 0.3
"""The MC-dropout rate the RL stage reads (the paper's: Table I's middle row, its risk signal): declared once."""
MC_N = 20
"""The MC-dropout forward passes the RL stage reads (the paper's), declared once beside ``MC_P``."""
PAPER_CONFIGS = ((0.2, 10), (MC_P, MC_N), (0.4, 20))
"""The (p, N) configurations of the paper's Table I (03_mc_dropout)."""
