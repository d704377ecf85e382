"""Starting files for a CVP variant: ``cvp-audit --new tabular|critic-loss|agent FILE``.

Each skeleton conforms as written -- the tabular one delegates every contract method to the
reference, the critic loss writes Alg. 2's two terms out in torch, the agent subclasses the
project's CVP-SAC agent without changing it -- and marks with ``# CHANGE`` the places a variant
replaces. The file it writes says on its first lines how to audit it; :func:`write_skeleton`
never overwrites a file.
"""

from __future__ import annotations

import keyword
from pathlib import Path

KINDS = ("tabular", "critic-loss", "agent")

_TABULAR = '''"""{module}: a tabular CVP variant (written by `cvp-audit --new tabular`).

Audit it from this file's folder:

    cvp-audit {module}:IMPL

As written, every method hands its arguments to the reference, so the audit passes. Replace the
bodies marked CHANGE with your own code, and delete the methods your variant does not provide
(the report lists them as "not provided"). The contract -- argument shapes, dtypes and what each
method returns -- is in reference/contract.py; the equations are the paper's Eq. 1, 3, 6, 8 and
Alg. 1, 2.
"""

from __future__ import annotations

from reference.validation import validate_inputs
from reference.impl import IMPLEMENTATION as REFERENCE


@validate_inputs  # malformed inputs get the contract's clear ValueError, as the built-in implementations do
class Variant:
    name = "{module}"  # the report's title; the file name in reports/audit/

    def bellman_residuals(self, q, states, actions, rewards, next_states, terminals, policy, *, gamma):
        # CHANGE: Eq. 1 solved for the noise, ε_i = r_i - (Q(s_i, a_i) - γ_i Q(s'_i, π(s'_i))); shape (N,)
        return REFERENCE.bellman_residuals(q, states, actions, rewards, next_states, terminals, policy, gamma=gamma)

    def tabular_posterior_mean(self, states, actions, rewards, next_states, terminals, policy, *,
                               n_states, n_actions, gamma, mu_q, sigma_q2, sigma_r2):
        # CHANGE: Eq. 6, the posterior mean of Q under independent N(μ_Q, σ_Q²) priors; shape (|S|, |A|)
        return REFERENCE.tabular_posterior_mean(states, actions, rewards, next_states, terminals, policy,
                                                n_states=n_states, n_actions=n_actions, gamma=gamma, mu_q=mu_q,
                                                sigma_q2=sigma_q2, sigma_r2=sigma_r2)

    def gp_posterior(self, x, x_next, rewards, terminals, x_query, *, kernel, lengthscales, kernel_variance,
                     gamma, mu_q, sigma_r2):
        # CHANGE: Eq. 3, (posterior mean (M,), posterior covariance (M, M)) of Q at x_query
        return REFERENCE.gp_posterior(x, x_next, rewards, terminals, x_query, kernel=kernel,
                                      lengthscales=lengthscales, kernel_variance=kernel_variance, gamma=gamma,
                                      mu_q=mu_q, sigma_r2=sigma_r2)

    def alg1_objective(self, params, states, actions, rewards, next_states, terminals, *, lengthscales,
                       kernel_variance, gamma, mu_q, sigma_r2):
        # CHANGE: Alg. 1, J(θ) = mean_s Q̂(s, π_θ(s)) with Q̂ from Eq. 3, and its gradient {{"W": .., "b": ..}}
        return REFERENCE.alg1_objective(params, states, actions, rewards, next_states, terminals,
                                        lengthscales=lengthscales, kernel_variance=kernel_variance, gamma=gamma,
                                        mu_q=mu_q, sigma_r2=sigma_r2)

    def alg2_critic_loss(self, q, states, actions, rewards, next_states, terminals, next_actions, pseudo_states,
                         pseudo_actions, *, n_samples, gamma, alpha, mu_q):
        # CHANGE: Alg. 2 / Eq. 4 on a tabular critic, (L, ∂L/∂Q) with the full gradient (target included)
        return REFERENCE.alg2_critic_loss(q, states, actions, rewards, next_states, terminals, next_actions,
                                          pseudo_states, pseudo_actions, n_samples=n_samples, gamma=gamma,
                                          alpha=alpha, mu_q=mu_q)

    def fit_tabular_q(self, states, actions, rewards, next_states, terminals, policy, p_pseudo, *, gamma, alpha,
                      mu_q):
        # CHANGE: Eq. 8's minimiser (nearest μ_Q where it is not unique), by your own optimiser
        return REFERENCE.fit_tabular_q(states, actions, rewards, next_states, terminals, policy, p_pseudo,
                                       gamma=gamma, alpha=alpha, mu_q=mu_q)


IMPL = Variant()
'''

_CRITIC_LOSS = '''"""{module}: a deep CVP critic loss (written by `cvp-audit --new critic-loss`).

Audit it from this file's folder:

    cvp-audit --critic-loss {module}:critic_loss

The audit wraps the function into the tabular contract (a Q table as the critic) and checks Eq. 4,
Alg. 2 and Eq. 8 / Claim 5 under both Bellman reductions, on the (2, |B|) stack of twin critics the
trainers pass, and with its TD target held fixed (target-network training). As written it is the
project's loss (impls/torch_impl/deep/regularisers.py: cvp_critic_loss), so the audit passes;
change the lines marked CHANGE. Train with it by passing the same function where the trainers call
cvp_critic_loss.
"""

from __future__ import annotations

import torch


def critic_loss(q_pred: torch.Tensor, td_target: torch.Tensor, q_pseudo: torch.Tensor, *, alpha: float,
                mu_q: float, n_samples: int, bellman_reduction: str = "sum"):
    """Alg. 2 for one critic or a stack of critics (leading axes broadcast, last axis = samples).

    q_pred, td_target: (..., |B|) -- Q(s, a) and r + γ_i Q̄(s', a'); q_pseudo: (..., 2|B|n) -- Q at the
    pseudo pairs (s_p ∈ {{s, s'}} of the batch, n actions each). Returns (bellman, prior), each of shape
    q_pred.shape[:-1].
    """
    td = q_pred - td_target
    # CHANGE: the Bellman term, Σ_B (Q(s,a) - y)² ("sum", Eq. 4 as printed) or its batch mean ("mean")
    bellman = (td * td).sum(-1) if bellman_reduction == "sum" else (td * td).mean(-1)
    batch = q_pred.shape[-1]                      # |B| from the last axis: the leading ones are the critics
    # CHANGE: the prior term, α / (|B| n) Σ (Q(s_p, a_p) - μ_Q)² (Alg. 2; erratum alg2-normaliser)
    prior = (alpha / (batch * n_samples)) * ((q_pseudo - mu_q) ** 2).sum(-1)
    return bellman, prior
'''

_AGENT = '''"""{module}: a deep CVP agent's update rule (written by `cvp-audit --new agent`).

Audit it from this file's folder:

    cvp-audit --agent {module}:make_agent

The audit builds the agent on random tabular MDPs (a Q table as each critic, a fixed policy),
trains it and compares where it ends with Eq. 8's minimiser (Claim 5), plus one-step checks of the
target update, the twin minimum and the pseudo pairs. As written it is the project's CVP-SAC on its
faithful update path, so the audit passes; override the methods marked CHANGE.
"""

from __future__ import annotations

from examples.deep_variants import agents
from impls.torch_impl.deep.sac import SACAgent


class Agent(SACAgent):
    """CVP-SAC with the update open for change."""

    def update(self, batch: dict, noise: dict | None = None) -> dict:
        # CHANGE: one update on a batch -- the critic step (Alg. 2: Bellman term + prior term at the pseudo
        # pairs), the actor step, the entropy coefficient, the Polyak average of the target critics.
        # As written, CVP-SAC's own (impls/torch_impl/deep/sac.py: SACAgent.update).
        return super().update(batch, noise)


def make_agent(dataset, policy, settings):
    """The factory the audit calls: ``settings`` holds the audit's γ, α, μ_Q, learning rate, τ, n ..."""
    return agents.tabular_agent(Agent, dataset, policy, settings)
'''

_TEMPLATES = {"tabular": _TABULAR, "critic-loss": _CRITIC_LOSS, "agent": _AGENT}


class SkeletonError(ValueError):
    """A skeleton cannot be written there (an existing file, a name Python cannot import)."""


def skeleton(kind: str, module: str) -> str:
    """The starting file of a ``kind`` variant that lives in module ``module``."""
    if kind not in _TEMPLATES:
        raise SkeletonError(f"unknown skeleton {kind!r}: use one of {', '.join(KINDS)}")
    return _TEMPLATES[kind].format(module=module)


def audit_command(kind: str, module: str) -> str:
    """The command that audits the skeleton (run from the file's folder)."""
    return {"tabular": f"cvp-audit {module}:IMPL",
            "critic-loss": f"cvp-audit --critic-loss {module}:critic_loss",
            "agent": f"cvp-audit --agent {module}:make_agent"}[kind]


def write_skeleton(kind: str, path: Path) -> str:
    """Write the skeleton to ``path`` (a new ``.py`` file whose stem is an importable name); return the
    command that audits it."""
    path = Path(path)
    if path.suffix != ".py":
        raise SkeletonError(f"{path}: a variant is a Python module; give a file name ending in .py "
                            f"(for example my_variant.py)")
    module = path.stem
    if not module.isidentifier() or keyword.iskeyword(module):
        raise SkeletonError(f"{path}: {module!r} cannot be imported as a module name; use letters, digits and "
                            f"underscores (for example my_variant.py)")
    if path.exists():
        raise SkeletonError(f"{path} exists; not overwriting it (choose another name, or delete it first)")
    if not path.parent.is_dir():
        raise SkeletonError(f"{path.parent} is not a folder; create it first")
    text = skeleton(kind, module)
    path.write_text(text, encoding="utf-8")
    return audit_command(kind, module)
