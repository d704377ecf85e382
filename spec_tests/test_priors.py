"""Definition 1 (conservative priors) and Appendix C (reward preprocessing)."""

from __future__ import annotations

import numpy as np
from hypothesis import assume, given
from hypothesis import strategies as st

from reference import priors
from reference.mdp import TabularDataset, all_deterministic_policies, dataset_from_pairs, policy_evaluation
from spec_tests.checks import assert_holds, check
from spec_tests.marks import clause
from spec_tests.strategies import GAMMAS, TabularProblem, mdps, tabular_problems
from spec_tests.test_tabular import posterior
from spec_tests.tolerances import LIMIT_LAMBDA

MU = st.sampled_from([-1.1, -0.6, -0.1, 0.1, 0.6, 1.1])


def visited_by_simulation(mdp, policy, starts):
    """supp(η^π) by running π for |S| steps from each start (terminal states end the run)."""
    seen = set()
    for s in starts:
        for _ in range(mdp.n_states):
            if mdp.terminal[s]:
                break
            seen.add(s)
            s = mdp.next_state[s][policy[s]]
    return seen


@clause("def:1")
@given(problem=tabular_problems(), mu_q=MU, starts=st.lists(st.integers(0, 4), min_size=1, max_size=3))
def test_definition1_by_enumeration(problem, mu_q, starts):
    """Definition 1 read literally: μ_Q < Q^π(s, a) for every action a at every state π visits."""
    starts = [s % problem.mdp.n_states for s in starts]
    q = policy_evaluation(problem.mdp, problem.policy)
    expected = all(mu_q < q[s, a] for s in visited_by_simulation(problem.mdp, problem.policy, starts)
                   for a in range(problem.mdp.n_actions))
    assert priors.is_conservative(problem.mdp, problem.policy, mu_q, starts) == expected


@clause("def:1", needs=("tabular_posterior_mean",), smallest_lambda=LIMIT_LAMBDA)
@given(problem=tabular_problems(gammas=st.just(0.0)), mu_q=MU, starts=st.lists(st.integers(0, 4), min_size=1))
def test_conservative_prior_keeps_greedy_selection_supported(impl, problem, mu_q, starts):
    check_conservative_prior_keeps_greedy_selection_supported(impl, problem, mu_q, starts)


@check
def check_conservative_prior_keeps_greedy_selection_supported(impl, problem, mu_q, starts):
    """γ = 0: under a prior conservative w.r.t. π (Definition 1), at every visited state with
    observed and unobserved actions the greedy posterior action is an observed one."""
    starts = [s % problem.mdp.n_states for s in starts]
    assume(priors.is_conservative(problem.mdp, problem.policy, mu_q, starts))
    q_hat = posterior(impl, problem, mu_q, LIMIT_LAMBDA)
    d = problem.dataset
    for s in visited_by_simulation(problem.mdp, problem.policy, starts):
        observed = {a for s2, a in zip(d.states, d.actions) if s2 == s}
        if observed and len(observed) < d.n_actions:
            assert_holds(f"greedy posterior action at visited state {s}", int(np.argmax(q_hat[s])) in observed,
                         f"the greedy action {int(np.argmax(q_hat[s]))} (Q̂ = {q_hat[s].tolist()}) is not among the "
                         f"observed actions {sorted(observed)}, although μ_Q = {mu_q:g} is conservative")


@clause("def:1", needs=("tabular_posterior_mean",), smallest_lambda=LIMIT_LAMBDA)
@given(mdp=mdps(gammas=st.just(0.0)), data=st.data(), mu_q=MU)
def test_definition1_is_necessary(impl, mdp, data, mu_q):
    policy = data.draw(st.tuples(*[st.integers(0, mdp.n_actions - 1)] * mdp.n_states), label="policy")
    check_definition1_is_necessary(impl, mdp, policy, mu_q)


@check
def check_definition1_is_necessary(impl, mdp, policy, mu_q):
    """App. B: Definition 1 is necessary. If μ_Q ≥ Q^π(s, a*) at a visited state, the dataset
    that observes only (s, a*) there makes the greedy posterior action not (strictly) a
    supported one."""
    assume(mdp.n_actions >= 2)
    q = policy_evaluation(mdp, policy)
    violations = [(s, a) for s in visited_by_simulation(mdp, policy, [0]) for a in range(mdp.n_actions)
                  if mu_q >= q[s, a]]
    assume(violations)
    s, a_star = violations[0]
    problem = TabularProblem(mdp=mdp, dataset=dataset_from_pairs(mdp, [(s, a_star)]), policy=policy)
    q_hat = posterior(impl, problem, mu_q, LIMIT_LAMBDA)
    others = [a for a in range(mdp.n_actions) if a != a_star]
    assert_holds(f"greedy posterior action at state {s}", q_hat[s, others].max() >= q_hat[s, a_star] - 1e-6,
                 f"with μ_Q = {mu_q:g} ≥ Q^π({s}, {a_star}) = {q[s, a_star]:g} and only ({s}, {a_star}) observed, "
                 f"the observed action's Q̂ = {q_hat[s, a_star]:.6g} exceeds every unobserved one "
                 f"(max {q_hat[s, others].max():.6g}) by {q_hat[s, a_star] - q_hat[s, others].max():.3g} > 1e-6")


@st.composite
def problems_containing_min_reward(draw):
    mdp = draw(mdps(max_states=4, max_actions=3, gammas=GAMMAS))
    live = [(s, a) for s in range(mdp.n_states) if not mdp.terminal[s] for a in range(mdp.n_actions)]
    worst = min(live, key=lambda sa: mdp.reward[sa[0]][sa[1]])
    extra = draw(st.lists(st.sampled_from(live), max_size=6))
    return mdp, dataset_from_pairs(mdp, [worst, *extra])


@clause("appC:rp")
@given(problem=problems_containing_min_reward(), mu_q=st.sampled_from([-1e-6, -0.1, -3.0]))
def test_reward_preprocessing_makes_any_negative_mean_conservative(problem, mu_q):
    """App. C: after r → r - r_min (r_min the smallest reward in D, which D contains) every
    deterministic policy's Q is ≥ 0 -- enumerated over all |A|^|S| policies -- so any μ_Q < 0
    is conservative w.r.t. every policy (Definition 1)."""
    mdp, data = problem
    shifted_data, r_min = priors.reward_preprocessing(data)
    assert min(shifted_data.rewards) == 0.0 and isinstance(shifted_data, TabularDataset)
    shifted = priors.shift_rewards(mdp, r_min)
    live = [s for s in range(mdp.n_states) if not mdp.terminal[s]]
    for pi in all_deterministic_policies(mdp.n_states, mdp.n_actions):
        assert np.all(policy_evaluation(shifted, pi)[live] >= -1e-12)
    assert priors.is_globally_conservative(shifted, mu_q, starts=live)
