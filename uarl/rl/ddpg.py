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

With demonstrations (``algo.demonstrations``, ``attach_demonstrations``; ``uarl.rl.demos``) it learns from the
expert beside its own steps:

* ``clone``: the actor cloned on the expert's commands (mean squared error of its tanh output, Adam), the
  target actor copied; ``warm_critic``: gradient steps of the critic alone on the demonstrations (TD targets
  of the target actor: the cloned actor's value), before any RL step (DDPGfD's pre-training);
* ``share``: that fraction of every batch drawn from the demonstrations (never evicted; their own generator,
  ``demo_rng``, kept by a checkpoint), the rest from the replay buffer (RLPD's symmetric sampling at 0.5);
* ``bc_weight`` lambda: the actor loss ``-lambda Q(s, pi(s)) / mean|Q| + mean_demo |pi(s) - a_expert|^2``
  (TD3+BC's, the cloning error on the batch's demonstrations only), with ``q_filter`` the cloning error kept
  only where Q(s, a_expert) > Q(s, pi(s)) (Nair et al. 2018);
* an agent with a cloned actor acts with it (plus its exploration noise) from the first step, not at random
  before ``learning_starts``.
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
        self.demo = None  # attach_demonstrations: tensors of the demonstrations, and their options
        self.demo_rng: np.random.Generator | None = None
        self.demo_options = None
        self.last_actor_terms: dict = {}  # the last actor update's loss terms (tests, diagnostics)
        super().__init__(*args, **kwargs)
        from stable_baselines3.common.logger import Logger

        # built directly too (not only through uarl.rl.algos, whose ``quiet`` does this for every algorithm): no
        # stable-baselines3 default logger, which makes an empty SB3-<time> folder in the temp dir per learn call
        self.set_logger(Logger(folder=None, output_formats=[]))

    def _excluded_save_params(self) -> list[str]:  # the demonstrations are an artifact of their own, not the model's
        return super()._excluded_save_params() + ["demo", "demo_rng", "demo_options", "last_actor_terms"]

    # ---- demonstrations ----------------------------------------------------------------
    def attach_demonstrations(self, demos, coefficients, options, seed: int) -> None:
        """Learn from ``demos`` (``uarl.rl.demos.Demonstrations``) with ``options`` (``DemonstrationsConfig``);
        the rewards are the run's (``coefficients``); the batches' demonstration rows come from a generator of
        the run's ``seed``."""
        from stable_baselines3.common.utils import obs_as_tensor

        dev = self.device
        self.demo = {"obs": obs_as_tensor(demos.obs, dev), "next_obs": obs_as_tensor(demos.next_obs, dev),
                     "actions": th.as_tensor(demos.actions, device=dev),
                     "labels": th.as_tensor(np.clip(demos.commands, -1.0, 1.0), device=dev),
                     "rewards": th.as_tensor(demos.reward(coefficients), device=dev)[:, None],
                     "dones": th.as_tensor(demos.terminations.astype(np.float32), device=dev)[:, None], "n": len(demos)}
        self.demo_options = options
        self.demo_rng = np.random.default_rng([int(seed), 0xDE30])

    def _demo_rows(self, n: int) -> dict:
        idx = th.as_tensor(self.demo_rng.integers(0, self.demo["n"], size=n), device=self.device)
        d = self.demo
        return {"obs": {k: v[idx] for k, v in d["obs"].items()}, "next_obs": {k: v[idx] for k, v in d["next_obs"].items()},
                "actions": d["actions"][idx], "labels": d["labels"][idx], "rewards": d["rewards"][idx], "dones": d["dones"][idx]}

    @property
    def demo_rows(self) -> int:
        """Demonstration rows in each batch of ``batch_size``."""
        if self.demo is None or not self.demo_options.share:
            return 0
        return int(round(self.demo_options.share * self.batch_size))

    def clone(self, epochs: int, lr: float, batch: int, seed: int) -> list[float]:
        """Behaviour cloning of the actor on the labels; the target actor copied. -> the mean loss of every epoch."""
        d, g = self.demo, th.Generator().manual_seed(int(seed))
        opt = th.optim.Adam(self.actor.parameters(), lr=lr)
        self.actor.set_training_mode(True)
        losses = []
        for _ in range(int(epochs)):
            perm, total = th.randperm(d["n"], generator=g).to(self.device), 0.0
            for i in range(0, d["n"], batch):
                idx = perm[i:i + batch]
                action, _ = self._actor_output({k: v[idx] for k, v in d["obs"].items()})
                loss = F.mse_loss(action, d["labels"][idx])
                opt.zero_grad()
                loss.backward()
                opt.step()
                total += loss.item() * len(idx)
            losses.append(total / d["n"])
        self.actor_target.load_state_dict(self.actor.state_dict())
        return losses

    def warm_critic(self, steps: int) -> list[float]:
        """``steps`` critic updates on demonstration batches alone (its target follows). -> their losses."""
        self.policy.set_training_mode(True)
        out = []
        for _ in range(int(steps)):
            b = self._demo_rows(self.batch_size)
            out.append(self._critic_step(b["obs"], b["actions"], b["next_obs"], b["rewards"], b["dones"], self.gamma))
            polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
            polyak_update(self.critic_batch_norm_stats, self.critic_batch_norm_stats_target, 1.0)
        return out

    def _sample_action(self, learning_starts: int, action_noise=None, n_envs: int = 1):
        if self.demo is not None and self.demo_options.clone_epochs:  # a cloned actor acts from the first step
            learning_starts = 0
        return super()._sample_action(learning_starts, action_noise, n_envs)

    # ---- the update ----------------------------------------------------------------------
    def _critic_step(self, obs, actions, next_obs, rewards, dones, discounts) -> float:
        with th.no_grad():
            next_actions = self.actor_target(next_obs)  # DDPG: no target policy noise
            next_q = th.cat(self.critic_target(next_obs, next_actions), dim=1)
            next_q, _ = th.min(next_q, dim=1, keepdim=True)
            target_q = rewards + (1 - dones) * discounts * next_q
        current_q = self.critic(obs, actions)
        critic_loss = sum(F.mse_loss(q, target_q) for q in current_q)
        self.critic.optimizer.zero_grad()
        critic_loss.backward()
        self.critic.optimizer.step()
        return critic_loss.item()

    def _batch(self, batch_size: int):
        """A replay batch with its last ``demo_rows`` rows from the demonstrations (their labels apart)."""
        k = self.demo_rows
        data = self.replay_buffer.sample(batch_size - k, env=self._vec_normalize_env)  # type: ignore[union-attr]
        discounts = data.discounts if data.discounts is not None else self.gamma
        if not k:
            return data.observations, data.actions, data.next_observations, data.rewards, data.dones, discounts, None
        b = self._demo_rows(k)
        if not isinstance(discounts, float):
            discounts = th.cat([discounts, th.full((k, 1), self.gamma, device=self.device)])
        return ({n: th.cat([v, b["obs"][n]]) for n, v in data.observations.items()}, th.cat([data.actions, b["actions"]]),
                {n: th.cat([v, b["next_obs"][n]]) for n, v in data.next_observations.items()},
                th.cat([data.rewards, b["rewards"]]), th.cat([data.dones, b["dones"]]), discounts, b["labels"])

    def _actor_loss(self, obs, labels) -> th.Tensor:
        action, pre = self._actor_output(obs)
        q = self.critic.q1_forward(obs, action)
        o = self.demo_options
        if o is not None and o.bc_weight > 0 and labels is not None:
            k = len(labels)
            lam = o.bc_weight / q.abs().mean().detach().clamp_min(1e-6)
            a_demo = action[-k:]
            err = (a_demo - labels).pow(2).sum(dim=1, keepdim=True)
            mask = th.ones_like(err)
            if o.q_filter:
                demo_obs = {n: v[-k:] for n, v in obs.items()}
                with th.no_grad():
                    mask = (self.critic.q1_forward(demo_obs, labels) > self.critic.q1_forward(demo_obs, a_demo)).float()
            bc = (mask * err).mean()
            loss = -lam * q.mean() + bc
            self.last_actor_terms = {"q": q.mean().item(), "lambda": lam.item(), "bc": bc.item(),
                                     "q_filter_kept": mask.mean().item()}
        else:
            loss = -q.mean()
        if self.preact_l2 > 0:
            loss = loss + self.preact_l2 * pre.pow(2).mean()
        return loss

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
            obs, actions, next_obs, rewards, dones, discounts, labels = self._batch(batch_size)
            critic_losses.append(self._critic_step(obs, actions, next_obs, rewards, dones, discounts))

            if self._n_updates > self.actor_warmup and self._n_updates % self.policy_delay == 0:
                actor_loss = self._actor_loss(obs, labels)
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
