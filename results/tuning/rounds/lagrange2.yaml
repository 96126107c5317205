note: >
  Round lagrange2 (written 2026-12-21, fourth sitting, after lagrange1 and before any of its runs; scored by
  RULE.md version 3). lagrange1 showed the absolute error (damage per km minus the budget) spanning three
  decades during training: several hundred per km early winds the integral up, and it falls by at most the
  budget per episode, so lr 1e-5 holds lambda at 0.6-2.0 (damage half the budget, 32% less distance) and lr
  1e-6 or the PID terms stay at 0.04-0.21 (damage 1.7-2.0 times the budget). This round changes only the error:
  algo.lagrangian.error relative, (damage per km - budget) / budget bounded to [-1, 1], so the integral
  unwinds as fast as it winds up. Gains: lagrange1's runs that came near the budget held lambda at 0.1-0.6; a
  bounded error of 1 per episode over the ~300 episodes of the first 25,000 transitions reaches 0.3 at an
  integral gain of 1e-3 and 0.9 at 3e-3; the PID variant adds kp 0.1 (lambda 0.1 at twice the budget, at
  once). The same budget (25 per km), agent, seeds and transitions as lagrange1; its reference keeps its
  records.
rule: 3
seeds: [100, 101, 102]
overrides:
  run.eval_episodes_per_map: 10
configs:
  - name: perception_ddpg_h2_g99
    overrides: {algo.encoder: perception, algo.history: 2, algo.gamma: 0.99, run.total_steps: 100000, run.checkpoint_every: 10000, algo.buffer_size: 100000}
  - name: lag25rel_i1e-3
    overrides: {algo.encoder: perception, algo.history: 2, algo.gamma: 0.99, run.total_steps: 100000, run.checkpoint_every: 10000, algo.buffer_size: 100000, algo.lagrangian: {budget: 25.0, lr: 1.0e-3, error: relative}}
  - name: lag25rel_i3e-3
    overrides: {algo.encoder: perception, algo.history: 2, algo.gamma: 0.99, run.total_steps: 100000, run.checkpoint_every: 10000, algo.buffer_size: 100000, algo.lagrangian: {budget: 25.0, lr: 3.0e-3, error: relative}}
  - name: lag25rel_pid
    overrides: {algo.encoder: perception, algo.history: 2, algo.gamma: 0.99, run.total_steps: 100000, run.checkpoint_every: 10000, algo.buffer_size: 100000, algo.lagrangian: {budget: 25.0, lr: 1.0e-3, kp: 0.1, error: relative}}
