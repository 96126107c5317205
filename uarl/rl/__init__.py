"""Stage 2, uncertainty-aware RL (paper §III-B, Algorithm 2): the risk-aware reward (``reward``), the
agent's view of the camera (``encoder``), the algorithms behind one registry (``algos``, ``ddpg``), one
resumable run and the fan-out of many (``train``), reading a run's logs (``logs``), the competence
evaluation of final policies (``competence``), the constrained agent (``lagrangian``) and the deployment gate
(``gate``); the study procedures that drive them (tuning, pilot, probe) are ``uarl.procedures``. Notebooks 05 and 08."""
