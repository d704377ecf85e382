"""The bench's yardstick: an eager PyTorch SAC update written the way CORL writes its CQL update
(``ContinuousCQL.train`` in CORL's ``algorithms/offline/cql.py``), with the CQL term or with the
CVP term of Alg. 2 in its place. Benchmark code only (the suite trains with
``impls.torch_impl.deep``); written from the structure of CORL's code, not copied:

* two separate critics (``FullyConnectedQFunction``: an nn.Sequential on cat(s, a); several
  actions per state by repeating the state), each called separately for every term;
* the actor (``TanhGaussianPolicy``) samples through ``TransformedDistribution(Normal,
  TanhTransform)`` and, for several actions per state, repeats the *state* before the network
  (so the actor runs n times per state);
* losses: α (``_alpha_and_alpha_loss``), actor (``_policy_loss``), critics (``_q_loss``: MSE
  Bellman terms plus CQL(H) with importance sampling, or CVP's α/(|B| n) Σ (Q - μ_Q)² over
  π-sampled actions at s and s'); three optimiser steps; Polyak target update.
"""

from __future__ import annotations

import copy
import itertools
import math

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from torch.distributions import Normal, TanhTransform, TransformedDistribution


def _repeat(t: torch.Tensor, n: int) -> torch.Tensor:
    """CORL extend_and_repeat(t, 1, n): (B, d) -> (B, n, d)."""
    return t.unsqueeze(1).repeat(1, n, 1)


class CorlQ(nn.Module):
    def __init__(self, obs_dim, action_dim, hidden=256, layers=3):
        super().__init__()
        sizes = [obs_dim + action_dim] + [hidden] * layers
        mods = []
        for a, b in itertools.pairwise(sizes):
            mods += [nn.Linear(a, b), nn.ReLU()]
        self.net = nn.Sequential(*mods, nn.Linear(hidden, 1))
        for m in self.net[:-1]:
            if isinstance(m, nn.Linear):
                nn.init.orthogonal_(m.weight, gain=math.sqrt(2))
                nn.init.constant_(m.bias, 0.0)
        nn.init.orthogonal_(self.net[-1].weight, gain=1e-2)
        nn.init.constant_(self.net[-1].bias, 0.0)

    def forward(self, obs, actions):
        batch = obs.shape[0]
        multiple = actions.ndim == 3 and obs.ndim == 2
        if multiple:
            obs = _repeat(obs, actions.shape[1]).reshape(-1, obs.shape[-1])
            actions = actions.reshape(-1, actions.shape[-1])
        q = self.net(torch.cat([obs, actions], -1)).squeeze(-1)
        return q.reshape(batch, -1) if multiple else q


class CorlActor(nn.Module):
    def __init__(self, obs_dim, action_dim, hidden=256, layers=3):
        super().__init__()
        sizes = [obs_dim] + [hidden] * layers
        mods = []
        for a, b in itertools.pairwise(sizes):
            mods += [nn.Linear(a, b), nn.ReLU()]
        self.base = nn.Sequential(*mods, nn.Linear(hidden, 2 * action_dim))
        nn.init.xavier_uniform_(self.base[-1].weight, gain=1e-2)
        nn.init.constant_(self.base[-1].bias, 0.0)
        self.log_std_multiplier = nn.Parameter(torch.tensor(1.0))
        self.log_std_offset = nn.Parameter(torch.tensor(-1.0))

    def forward(self, obs, repeat=None):
        if repeat is not None:
            obs = _repeat(obs, repeat)
        mean, log_std = torch.chunk(self.base(obs), 2, dim=-1)
        log_std = torch.clamp(self.log_std_multiplier * log_std + self.log_std_offset, -20.0, 2.0)
        dist = TransformedDistribution(Normal(mean, torch.exp(log_std)), TanhTransform(cache_size=1))
        a = dist.rsample()
        return a, dist.log_prob(a).sum(-1)


class CorlStyleSAC:
    """One CORL-style update per ``train(batch)``; ``regulariser`` "cql" (CORL) or "cvp" (Alg. 2);
    ``hidden`` x ``layers``: the networks (CORL's 3 x 256 by default; the bench's smoke run shrinks them)."""

    def __init__(self, obs_dim, action_dim, *, regulariser="cql", n_actions=10, alpha=1e-4, mu_q=0.0,
                 cql_alpha=10.0, gamma=0.99, tau=5e-3, seed=0, hidden=256, layers=3):
        torch.manual_seed(seed)
        self.qf1, self.qf2 = CorlQ(obs_dim, action_dim, hidden, layers), CorlQ(obs_dim, action_dim, hidden, layers)
        self.target_qf1, self.target_qf2 = copy.deepcopy(self.qf1), copy.deepcopy(self.qf2)
        self.actor = CorlActor(obs_dim, action_dim, hidden, layers)
        self.log_alpha = nn.Parameter(torch.zeros(()))
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), 3e-5)
        self.critic_opt = torch.optim.Adam(list(self.qf1.parameters()) + list(self.qf2.parameters()), 3e-4)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], 3e-5)
        self.regulariser, self.n, self.alpha, self.mu_q, self.cql_alpha = regulariser, n_actions, alpha, mu_q, cql_alpha
        self.gamma, self.tau, self.action_dim, self.target_entropy = gamma, tau, action_dim, -float(action_dim)

    def train(self, batch):
        obs, actions, rewards, next_obs, dones = batch
        new_actions, log_pi = self.actor(obs)
        alpha_loss = -(self.log_alpha * (log_pi + self.target_entropy).detach()).mean()
        alpha = self.log_alpha.exp()
        q_new = torch.min(self.qf1(obs, new_actions), self.qf2(obs, new_actions))
        policy_loss = (alpha * log_pi - q_new).mean()

        q1_pred, q2_pred = self.qf1(obs, actions), self.qf2(obs, actions)
        next_actions, _ = self.actor(next_obs)
        target_q = torch.min(self.target_qf1(next_obs, next_actions), self.target_qf2(next_obs, next_actions))
        td_target = rewards + (1.0 - dones) * self.gamma * target_q.detach()
        qf_loss = F.mse_loss(q1_pred, td_target.detach()) + F.mse_loss(q2_pred, td_target.detach())
        B, n = obs.shape[0], self.n
        if self.regulariser == "cql":
            rand = actions.new_empty((B, n, self.action_dim), requires_grad=False).uniform_(-1, 1)
            cur, cur_logp = self.actor(obs, repeat=n)
            nxt, nxt_logp = self.actor(next_obs, repeat=n)
            cur, cur_logp, nxt, nxt_logp = cur.detach(), cur_logp.detach(), nxt.detach(), nxt_logp.detach()
            density = np.log(0.5 ** self.action_dim)
            for qf, q_pred in ((self.qf1, q1_pred), (self.qf2, q2_pred)):
                q_rand, q_cur, q_nxt = qf(obs, rand), qf(obs, cur), qf(obs, nxt)
                torch.std(torch.cat([q_rand, q_pred.unsqueeze(1), q_nxt, q_cur], 1), dim=1)   # CORL logs it
                cat = torch.cat([q_rand - density, q_nxt - nxt_logp, q_cur - cur_logp], 1)
                ood = torch.logsumexp(cat, dim=1)
                qf_loss = qf_loss + self.cql_alpha * (ood - q_pred).mean()
        else:
            states_p = torch.cat([obs, next_obs], 0)
            a_p, _ = self.actor(states_p, repeat=n)
            a_p = a_p.detach()
            for qf in (self.qf1, self.qf2):
                dev = qf(states_p, a_p) - self.mu_q
                qf_loss = qf_loss + self.alpha / (B * n) * (dev * dev).sum()

        self.alpha_opt.zero_grad()
        alpha_loss.backward()
        self.alpha_opt.step()
        self.actor_opt.zero_grad()
        policy_loss.backward()
        self.actor_opt.step()
        self.critic_opt.zero_grad()
        qf_loss.backward(retain_graph=True)
        self.critic_opt.step()
        with torch.no_grad():
            for tgt, src in ((self.target_qf1, self.qf1), (self.target_qf2, self.qf2)):
                for tp, sp in zip(tgt.parameters(), src.parameters()):
                    tp.data.copy_((1 - self.tau) * tp.data + self.tau * sp.data)
        return float(qf_loss.detach())
