"""DDPG (stable-baselines3's) with two stabilisers of its first updates, both inside DDPG.

Diagnosed on the baseline (``diagnostics.csv`` of a run, see README "Learning
robustness"): during the first few hundred updates after ``learning_starts`` the critic
is still almost flat (Q sd ~0.01 over replay states) and the actor follows its arbitrary
action gradient until its tanh saturates (|steering| ~0.96 on 68% of the replay states
after 250 updates); the car then spins off the road and the distance per episode falls
below the random policy's for thousands of steps. Two remedies:

* ``actor_warmup``: the first ``actor_warmup`` gradient steps update only the critic (and
  its target); the actor starts from a critic that has seen the data. This is DDPG's own
  update, delayed for the actor (TD3's policy delay carried to the start of training).
* ``preact_l2``: ``preact_l2 * mean(u^2)`` added to the actor loss, u the actor's
  pre-tanh output: keeps the actor out of tanh's flat tails, where its gradient vanishes
  (the action-L2 term of OpenAI baselines' DDPG, on the pre-activation).

Both at 0 give the update of stable-baselines3's DDPG.
"""

from __future__ import annotations

import numpy as np
import torch as th
import torch.nn.functional as F
from stable_baselines3 import DDPG as _SB3DDPG
from stable_baselines3.common.utils import polyak_update


class DDPG(_SB3DDPG):
    def __init__(self, *args, actor_warmup: int = 0, preact_l2: float = 0.0, **kwargs) -> None:
        self.actor_warmup, self.preact_l2 = int(actor_warmup), float(preact_l2)
        super().__init__(*args, **kwargs)

    def _actor_output(self, obs) -> tuple[th.Tensor, th.Tensor]:
        features = self.actor.extract_features(obs, self.actor.features_extractor)
        pre = self.actor.mu[:-1](features)  # mu ends with the tanh of the squashed output
        return th.tanh(pre), pre

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])
        actor_losses, critic_losses = [], []
        for _ in range(gradient_steps):
            self._n_updates += 1
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            discounts = data.discounts if data.discounts is not None else self.gamma
            with th.no_grad():
                next_actions = self.actor_target(data.next_observations)  # DDPG: no target policy noise
                next_q = th.cat(self.critic_target(data.next_observations, next_actions), dim=1)
                next_q, _ = th.min(next_q, dim=1, keepdim=True)
                target_q = data.rewards + (1 - data.dones) * discounts * next_q
            current_q = self.critic(data.observations, data.actions)
            critic_loss = sum(F.mse_loss(q, target_q) for q in current_q)
            critic_losses.append(critic_loss.item())
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()

            if self._n_updates > self.actor_warmup and self._n_updates % self.policy_delay == 0:
                action, pre = self._actor_output(data.observations)
                actor_loss = -self.critic.q1_forward(data.observations, action).mean()
                if self.preact_l2 > 0:
                    actor_loss = actor_loss + self.preact_l2 * pre.pow(2).mean()
                actor_losses.append(actor_loss.item())
                self.actor.optimizer.zero_grad()
                actor_loss.backward()
                self.actor.optimizer.step()
                polyak_update(self.actor.parameters(), self.actor_target.parameters(), self.tau)
                polyak_update(self.actor_batch_norm_stats, self.actor_batch_norm_stats_target, 1.0)
            polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
            polyak_update(self.critic_batch_norm_stats, self.critic_batch_norm_stats_target, 1.0)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        if actor_losses:
            self.logger.record("train/actor_loss", np.mean(actor_losses))
        self.logger.record("train/critic_loss", np.mean(critic_losses))
