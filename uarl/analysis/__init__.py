"""The analysis of the study's runs (paper §IV), each module named by what it computes: per-run metrics
(``metrics``), effects between conditions over seeds (``effects``, on the statistics of ``stats``), the
conditions' roles (``conditions``), the speed penalty's dose-response (``dose``), deployment (``deployment``),
the mechanism behind a null (``mechanism``), the examples the figures show (``examples``), the claims ledger
(``ledger``), the answer in words (``answer``), the pre-registration (``prereg``) and the protocols that
declare which of these a study runs (``protocol``, its analyses in ``sections``); the figures (``plots``,
``animation``), the paper's own numbers (``paper``), the risk signals' validity (``validity``) and the learning
comparison of configurations (``compare``). Notebook 07; imports no simulator."""
