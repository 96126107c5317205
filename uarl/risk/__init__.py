"""Risk signals: the estimators that turn a camera image into the risk factor g of the reward
(``estimators``: MC dropout as in the paper, placebos, doses, an oracle; a registry with roles) and
the study of whether a signal predicts a collision (``study``). Notebooks 03, 04 and 06."""
