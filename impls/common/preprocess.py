"""Dataset preprocessing shared by every deep trainer and framework (NumPy only).

What CORL does to a D4RL dataset before training, plus App. C's reward preprocessing:

* state normalisation (CORL ``normalize``): s -> (s - mean) / (std + 1e-3), mean and std of the
  dataset's observations, applied to observations, next observations, and in evaluation;
* reward normalisation (CORL ``normalize_reward`` / ``modify_reward`` for locomotion):
  r -> r · 1000 / (max episode return - min episode return). CORL cuts episodes at terminals or
  after 1000 steps (``return_reward_range``); we cut at terminals and timeouts, which our datasets
  record (for D4RL's 1000-step locomotion episodes the two agree);
* reward preprocessing RP (App. C, ``reference.priors.reward_preprocessing``): r -> r - min_D r,
  with μ_Q = 0, applied after the reward normalisation. Evaluation returns always use the
  environment's own rewards.

μ_Q: the setting ``mu_q`` is a number or "rp"; what it means is decided here alone
(:func:`prior_mean_and_shift`), and every agent reads the μ_Q its loss uses from
``Prepared.mu_q`` (a number: 0 under RP), for a dataset (:func:`prepare`) and for an online
agent's stand-in (:func:`online_data`) alike.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from impls.common.stability import returns_to_go


@dataclass(frozen=True)
class Prepared:
    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_observations: np.ndarray
    terminals: np.ndarray
    state_mean: np.ndarray
    state_std: np.ndarray
    reward_scale: float          # r_train = (r * reward_scale) - reward_shift
    reward_shift: float
    mu_q: float                  # the μ_Q the critic loss uses (0 under RP)
    q_bound: float               # |Q| beyond which a run counts as diverged (in training reward units)
    mean_return_to_go: float = 0.0   # the training rewards' mean discounted return-to-go (adaptive α's bound)
    value_scale: float = 1.0     # max |r_train| / (1 - γ): the largest |Q| any policy can have (μ_Q aside)

    def __len__(self) -> int:
        return len(self.rewards)

    def info(self) -> dict:
        return {"reward_scale": self.reward_scale, "reward_shift": self.reward_shift, "mu_q": self.mu_q,
                "q_bound": self.q_bound, "n_transitions": len(self)}


def episode_returns(rewards: np.ndarray, terminals: np.ndarray, timeouts: np.ndarray) -> np.ndarray:
    """Returns of the episodes, cut after every terminal or timeout; a trailing partial episode counts."""
    ends = np.flatnonzero((terminals > 0) | (timeouts > 0))
    bounds = np.concatenate([[-1], ends, [len(rewards) - 1]]) if (len(ends) == 0 or ends[-1] != len(rewards) - 1) \
        else np.concatenate([[-1], ends])
    csum = np.concatenate([[0.0], np.cumsum(rewards.astype(np.float64))])
    rets = csum[bounds[1:] + 1] - csum[bounds[:-1] + 1]
    return rets[bounds[1:] > bounds[:-1]]


def prior_mean_and_shift(mu_q, rewards: np.ndarray) -> tuple[float, float]:
    """(μ_Q, reward shift) of the setting ``mu_q`` on the training ``rewards``: a number is μ_Q
    itself with the rewards unshifted; "rp" is App. C's reward preprocessing, r -> r - min_D r with
    μ_Q = 0 (the training rewards are then r - shift)."""
    if isinstance(mu_q, str):                             # "rp" (deep_configs.validate admits no other string)
        return 0.0, float(rewards.min())
    return float(mu_q), 0.0


def prepare(dataset, cfg, *, divergence_q_factor: float = 100.0) -> Prepared:
    """Apply ``cfg``'s normalisations (and RP when ``cfg.mu_q == "rp"``) to ``dataset``."""
    obs = dataset.observations.astype(np.float32)
    nxt = dataset.next_observations.astype(np.float32)
    if getattr(cfg, "normalize_states", False):
        mean, std = dataset.state_mean_std(getattr(cfg, "state_norm_eps", 1e-3))
    else:
        mean, std = np.zeros(obs.shape[1], np.float32), np.ones(obs.shape[1], np.float32)
    r = dataset.rewards.astype(np.float64)
    scale = 1.0
    if getattr(cfg, "reward_normalization", "none") == "corl":
        rets = episode_returns(r, dataset.terminals, dataset.timeouts)
        spread = float(rets.max() - rets.min()) if len(rets) else 0.0
        if not spread > 0:
            raise ValueError("reward_normalization='corl' needs episodes with different returns; this dataset "
                             f"has {len(rets)} episode(s) with return spread {spread}. Use --set "
                             "reward_normalization=none")
        scale = 1000.0 / spread
    r = r * scale
    mu, shift = prior_mean_and_shift(getattr(cfg, "mu_q", 0.0), r)
    r = r - shift
    gamma = getattr(cfg, "gamma", 0.99)
    r_abs = max(float(np.abs(r).max()), 1e-6)
    q_bound = divergence_q_factor * r_abs / (1.0 - gamma) + abs(float(mu))
    rtg = returns_to_go(r, dataset.terminals, dataset.timeouts, gamma)
    return Prepared(observations=(obs - mean) / std, actions=dataset.actions.astype(np.float32),
                    rewards=r.astype(np.float32), next_observations=(nxt - mean) / std,
                    terminals=dataset.terminals.astype(np.float32), state_mean=mean, state_std=std,
                    reward_scale=float(scale), reward_shift=float(shift), mu_q=float(mu), q_bound=float(q_bound),
                    mean_return_to_go=float(rtg.mean()), value_scale=float(r_abs / (1.0 - gamma)))


def online_data(obs_dim: int, action_dim: int, cfg) -> Prepared:
    """The stand-in dataset of an agent trained online: one zero transition, identity state
    normalisation, no reward scaling, μ_Q the config's (0 for "rp": the one zero reward needs no
    shift), no |Q| bound."""
    rewards = np.zeros(1, np.float32)
    mu, shift = prior_mean_and_shift(getattr(cfg, "mu_q", 0.0), rewards)
    return Prepared(observations=np.zeros((1, obs_dim), np.float32),
                    actions=np.zeros((1, action_dim), np.float32), rewards=rewards,
                    next_observations=np.zeros((1, obs_dim), np.float32),
                    terminals=np.zeros(1, np.float32), state_mean=np.zeros(obs_dim, np.float32),
                    state_std=np.ones(obs_dim, np.float32), reward_scale=1.0, reward_shift=shift,
                    mu_q=mu, q_bound=float("inf"))
