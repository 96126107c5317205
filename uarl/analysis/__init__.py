"""The analysis of the study's runs (paper §IV): per-seed metrics, intervals, the frontier and the
answer (``study``), the second edition's statistics (``stats``), the pre-registration (``prereg``),
the claims ledger (``claims``), the figures (``plots``), the paper's own numbers (``paper``) and the
learning comparison of configurations (``compare``). Notebook 07; imports no simulator."""
