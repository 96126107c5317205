"""Stage 1, imitation learning (paper §III-A, Table I): the ResNet18 with dropout after every block
(``model``), its Huber training and ensemble members (``train``), and MC dropout's mean and unbiased
variance with the Table I metrics (``uncertainty``). Notebooks 02 and 03."""
