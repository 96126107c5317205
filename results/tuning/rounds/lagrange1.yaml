note: >
  Round lagrange1 (written 2026-12-21, fourth sitting, before any of its runs; scored by RULE.md version 3):
  the gains of the constrained agent (algo.lagrangian, issue 44) on the chosen agent
  perception_ddpg_h2_g99, at a budget of 25 collision damage per km (v_impact^2 summed per km driven).
  The budget: about half of what the chosen agent's reference runs on these seeds (100-102, drive2) do in
  the second half of their training (43, 92, 46 per km; 235, 86, 82 over all of training after the random
  warm-up), so the constraint binds where RULE.md version 3 measures it. The study's budget will be the
  pilot's constant-placebo damage instead (issue 44); this round tunes how the multiplier follows a budget.
  The gain scales come from replaying the controller open-loop on the references' episode logs (damage per
  km of several hundred in the first quarter winds the integral up: lr 1e-5 ends near 0.8-3.8, lr 1e-6 near
  0.1-0.4, against l_coll 0.1; kp 1e-3 spikes to 5-8 on short episodes, so kp and kd are 1e-4): an integral
  gain each side of that, and a PID controller. The reference (no constraint) keeps its records.
rule: 3
seeds: [100, 101, 102]
overrides:
  run.eval_episodes_per_map: 10
configs:
  - name: perception_ddpg_h2_g99
    overrides: {algo.encoder: perception, algo.history: 2, algo.gamma: 0.99, run.total_steps: 100000, run.checkpoint_every: 10000, algo.buffer_size: 100000}
  - name: lag25_i1e-6
    overrides: {algo.encoder: perception, algo.history: 2, algo.gamma: 0.99, run.total_steps: 100000, run.checkpoint_every: 10000, algo.buffer_size: 100000, algo.lagrangian: {budget: 25.0, lr: 1.0e-6}}
  - name: lag25_i1e-5
    overrides: {algo.encoder: perception, algo.history: 2, algo.gamma: 0.99, run.total_steps: 100000, run.checkpoint_every: 10000, algo.buffer_size: 100000, algo.lagrangian: {budget: 25.0, lr: 1.0e-5}}
  - name: lag25_pid
    overrides: {algo.encoder: perception, algo.history: 2, algo.gamma: 0.99, run.total_steps: 100000, run.checkpoint_every: 10000, algo.buffer_size: 100000, algo.lagrangian: {budget: 25.0, lr: 1.0e-6, kp: 1.0e-4, kd: 1.0e-4}}
