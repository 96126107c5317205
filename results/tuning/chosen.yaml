# The agent configuration the tuning chose (RULE.md, applied by uarl.rl.tuning.winner to round 1's
# summary): the first study's DDPG configuration (params/v1.yaml), score 0.133 (seeds 100-102), far
# from the goal; params/paper.yaml uses it until a later round does better (round 2: rounds/round2.yaml).
config: round1/ddpg_v1
overrides: {}
speed: {}   # run.risk_schedule aligned measured no gain end to end (make bench, Intel Xeon: aware/baseline 1.84 vs 1.87)
estimator_params: {}
