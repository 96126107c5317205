# The agent configuration the tuning chose (RULE.md, applied by uarl.rl.tuning.winner to the last
# round, round 3): round 2's ddpg_v1_60k, the first study's DDPG configuration (params/v1.yaml) at
# 60,000 transitions (the replay buffer keeps them all), score 0.233 (seeds 100-102; tied with
# sac_60k at 0.233, ahead on the worst training map's off-road rate 0.37 vs 0.43); 2 more seeds in
# rounds/confirm3.yaml. It does NOT meet the competence goal (README, issue 18).
config: round3/ddpg_v1_60k
overrides: {run.total_steps: 60000, run.checkpoint_every: 10000, algo.buffer_size: 60000}
speed: {}   # run.risk_schedule aligned measured no gain end to end (make bench, Intel Xeon: aware/baseline 1.84 vs 1.87)
estimator_params: {}
