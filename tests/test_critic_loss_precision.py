"""Float32-aware verdicts for deep critic losses (issue 36, item 3): the critic-loss wrapping tells a loss
that computes in float32 from one that computes in float64 (spec_tests/deep_variants.py: ``precision``);
its float32 yardstick -- the project's own loss computed in float32 -- is the closed form up to float32
rounding and no closer; a check judges a float32 loss at 10 · max(1, r) times its float64 tolerance, r
the yardstick's error there (spec_tests/checks.py: ``Float32Judge``); and those tolerances pass a correct
float32 loss without hiding a small but real error."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from reference.mdp import TabularDataset, TabularMDP
from spec_tests import tolerances
from spec_tests.checks import CheckFailure, assert_close, check
from spec_tests.deep_variants import critic_loss_variant
from spec_tests.strategies import TabularProblem
from spec_tests.test_deep_critic_loss import check_target_network_fixed_point, check_twin_stack_is_row_by_row
from spec_tests.test_losses import (
    check_alg2_estimates_eq4,
    check_alg2_loss_and_gradient,
    check_fit_reaches_eq8_minimiser,
)

VARIANTS = "examples.deep_variants.critic_losses"
TORCH_LOSS = "impls.torch_impl.deep.regularisers:cvp_critic_loss"
#: the prior weight of the loss below, relative to the paper's: a 0.1 % error
WEIGHT_ERROR = 1.001
SLIGHTLY_WRONG = f"{__name__}:prior_weight_off_by_a_tenth_of_a_percent_in_float32"


def prior_weight_off_by_a_tenth_of_a_percent_in_float32(q_pred: torch.Tensor, td_target: torch.Tensor,
                                                        q_pseudo: torch.Tensor, *, alpha: float, mu_q: float,
                                                        n_samples: int, bellman_reduction: str = "sum"):
    """Alg. 2 in float32 (as ``in_float32``) with the prior weight 1.001 α/(|B|n): a real error, four orders
    of magnitude above float32's relative rounding (~6e-8) and far below any O(1) formula error."""
    q_pred, td_target, q_pseudo = (x.to(torch.float32) for x in (q_pred, td_target, q_pseudo))
    td = q_pred - td_target
    bellman = (td * td).sum(-1) if bellman_reduction == "sum" else (td * td).mean(-1)
    dev = q_pseudo - mu_q
    prior = (WEIGHT_ERROR * alpha / (q_pred.shape[-1] * n_samples)) * (dev * dev).sum(-1)
    return bellman, prior


@pytest.mark.parametrize(("path", "precision"), [
    ("impls.torch_impl.deep.regularisers:cvp_critic_loss", "float64"),
    ("impls.jax_impl.deep.regularisers:cvp_critic_loss", "float64"),
    (f"{VARIANTS}:detached_target", "float64"),
    (f"{VARIANTS}:in_float32", "float32"),
    (f"{VARIANTS}:half_normaliser_in_float32", "float32"),
    (SLIGHTLY_WRONG, "float32"),
])
def test_precision_is_probed_from_the_loss_itself(path, precision):
    assert critic_loss_variant(path).precision() == precision


@pytest.mark.parametrize("path", ["impls.torch_impl.deep.regularisers:cvp_critic_loss",
                                  "impls.jax_impl.deep.regularisers:cvp_critic_loss"])
def test_float32_yardstick_is_the_closed_form_up_to_float32_rounding(path):
    calibration = critic_loss_variant(path, bellman_reduction="sum").float32_calibration()
    assert calibration.precision() == "float32"
    rng = np.random.default_rng(7)
    batch, n, alpha, mu = 6, 2, 0.3, 0.1
    q, y, qp = rng.normal(size=batch), rng.normal(size=batch), rng.normal(size=2 * batch * n)
    bellman, prior = calibration.loss_terms(q, y, qp, alpha=alpha, mu_q=mu, n_samples=n, bellman_reduction="sum")
    by_hand = ((q - y) ** 2).sum(), alpha / (batch * n) * ((qp - mu) ** 2).sum()
    for got, want in zip((bellman, prior), by_hand):
        assert abs(float(got) - want) <= 1e-6 * abs(want)          # float32: ~1e-7 relative
        assert float(got) != want                                  # and not float64's answer


# ------------------------------------------------------------- the tolerance, by hand

class _Loss:
    """A stand-in for a wrapped critic loss: a value, a precision and a float32 calibration."""

    def __init__(self, value: float, precision: str = "float32", calibration: _Loss | None = None):
        self.value, self._precision, self._calibration = value, precision, calibration

    def precision(self) -> str:
        return self._precision

    def float32_calibration(self) -> _Loss:
        return self._calibration


@check
def check_value(impl, expected):
    assert_close("the value", impl.value, expected, rtol=1e-8, atol=1e-8, expected_from="by hand")


@pytest.mark.parametrize("r", [300.0, 0.25])
def test_float32_tolerance_is_ten_times_the_calibrations_error_in_float64_tolerances(r):
    """The calibration misses the expected value by r float64 tolerances; a float32 loss then passes within
    10 · max(1, r) of them plus 10 float32 ulps of the expected value, and fails just beyond; a float64 loss
    is held to the float64 tolerance whatever its calibration."""
    expected = 3.0
    tol64 = 1e-8 + 1e-8 * expected
    calibration = _Loss(expected + r * tol64)
    allowed = 10 * max(1.0, r) * tol64 + 10 * 2.0 ** -23 * expected
    check_value(_Loss(expected + 0.99 * allowed, calibration=calibration), expected)
    check_value(_Loss(expected - 0.99 * allowed, calibration=calibration), expected)
    with pytest.raises(CheckFailure, match="float32 tolerance") as failure:
        check_value(_Loss(expected + 1.01 * allowed, calibration=calibration), expected)
    assert failure.value.ratio == pytest.approx(1.01, rel=1e-6)
    assert f"misses by {r:.3g}× the float64 tolerance" in str(failure.value)
    with pytest.raises(CheckFailure) as failure:
        check_value(_Loss(expected + 1.01 * tol64, precision="float64", calibration=calibration), expected)
    assert failure.value.ratio == pytest.approx(1.01, rel=1e-6) and "float32" not in str(failure.value)


class _Raising(_Loss):
    @property
    def value(self):
        raise RuntimeError("the calibration cannot run here")

    @value.setter
    def value(self, _):
        pass


@pytest.mark.parametrize(("calibration", "why"), [(_Loss(float("nan")), "is not finite here"),
                                                   (_Raising(0.0), "raised RuntimeError")])
def test_float32_tolerance_without_a_calibrated_error_is_ten_float64_tolerances(calibration, why):
    """A calibration that gives no finite error at an assertion (NaN, or it raised before it): the floor,
    10 float64 tolerances plus 10 float32 ulps, and the message says why."""
    expected, tol64 = 3.0, 1e-8 + 3e-8
    allowed = 10 * tol64 + 10 * 2.0 ** -23 * expected
    check_value(_Loss(expected + 0.99 * allowed, calibration=calibration), expected)
    with pytest.raises(CheckFailure, match=why) as failure:
        check_value(_Loss(expected + 1.01 * allowed, calibration=calibration), expected)
    assert failure.value.ratio == pytest.approx(1.01, rel=1e-6)


# ----------------------------------------------------- real checks on a float32 loss

def _problems() -> list[TabularProblem]:
    """Two small problems: one with bootstrapping (γ = 0.9) and a repeated pair, one at γ = 0."""
    mdp = TabularMDP(next_state=((1, 2), (2, 0), (0, 1)), reward=((0.5, -0.25), (1.0, 0.0), (-0.5, 0.75)),
                     terminal=(False, False, False), gamma=0.9)
    data = TabularDataset(n_states=3, n_actions=2, states=(0, 1, 2, 0, 1), actions=(0, 0, 1, 1, 0),
                          rewards=(0.5, 1.0, 0.75, -0.25, 1.0), next_states=(1, 2, 1, 2, 2),
                          terminals=(False, False, True, False, False))
    mdp0 = TabularMDP(next_state=mdp.next_state, reward=mdp.reward, terminal=mdp.terminal, gamma=0.0)
    return [TabularProblem(mdp=mdp, dataset=data, policy=(1, 0, 1)),
            TabularProblem(mdp=mdp0, dataset=data, policy=(0, 1, 0))]


P_PSEUDO = np.array([[0.3, 0.1], [0.0, 0.25], [0.2, 0.15]])
COUNTS = np.array([[2, 2], [4, 0], [1, 3]])      # n = 4 pseudo-actions per state reproducing π (eq:4's check)


def _checks(impl, problem):
    """The checks of every clause a critic loss is audited on, on fixed inputs (α = 1, μ_Q = 0.5)."""
    rng = np.random.default_rng(11)
    twin = rng.normal(size=(2, 4)), rng.normal(size=(2, 4)), rng.normal(size=(2, 16))
    return {"eq:4": lambda: check_alg2_estimates_eq4(impl, problem, COUNTS, 1.0, 0.5, 3),
            "alg:2": lambda: check_alg2_loss_and_gradient(impl, problem, 1.0, 0.5, 2, 3),
            "alg:2 (twin stack)": lambda: check_twin_stack_is_row_by_row(impl, *twin, 1.0, 0.5, 2),
            "eq:8": lambda: check_fit_reaches_eq8_minimiser(impl, problem, P_PSEUDO, 1.0, 0.5),
            "alg:2-target": lambda: check_target_network_fixed_point(impl, problem, P_PSEUDO, 1.0, 0.5)}


@pytest.mark.parametrize("problem", _problems(), ids=["gamma0.9", "gamma0"])
def test_float32_loss_passes_at_float32_tolerances_and_fails_at_float64_ones(problem):
    """``in_float32`` passes every check at the float32 tolerances; the same checks without the float32
    judgement (``__wrapped__``: the check as written, float64 tolerances) fail it on the loss value, as the
    loss value by hand does -- the float32 tolerances are what let it pass."""
    impl = critic_loss_variant(f"{VARIANTS}:in_float32")
    for run in _checks(impl, problem).values():
        run()
    d = problem.dataset
    rng = np.random.default_rng(3)
    q = rng.normal(size=(d.n_states, d.n_actions))
    pseudo_states = np.repeat(np.concatenate([d.s, d.s_next]), 2)
    pseudo_actions = rng.integers(0, d.n_actions, len(pseudo_states))
    value = impl.alg2_critic_loss(q, *problem.data_args(), problem.pi[d.s_next], pseudo_states, pseudo_actions,
                                  n_samples=2, gamma=problem.gamma, alpha=1.0, mu_q=0.5)[0]
    target = d.r + np.where(d.done, 0.0, problem.gamma) * q[d.s_next, problem.pi[d.s_next]]
    by_hand = ((q[d.s, d.a] - target) ** 2).sum() + 1.0 / (len(d) * 2) * ((q[pseudo_states, pseudo_actions] - 0.5)
                                                                         ** 2).sum()
    assert abs(value - by_hand) > tolerances.EXACT_ATOL + tolerances.EXACT_RTOL * abs(by_hand)   # float32 shows
    with pytest.raises(CheckFailure, match=r"Alg\. 2 loss L"):
        check_alg2_loss_and_gradient.__wrapped__(impl, problem, 1.0, 0.5, 2, 3)


@pytest.mark.parametrize("problem", _problems(), ids=["gamma0.9", "gamma0"])
def test_float32_tolerances_do_not_hide_a_small_real_error(problem):
    """A prior weight off by 0.1 %, in float32: the loss-value clauses (eq:4, alg:2) and the fits (eq:8,
    alg:2-target) fail at the float32 tolerances, each by a wide margin, where ``in_float32`` passes the
    same checks on the same inputs (above); the twin stack, which the error leaves intact, passes."""
    impl = critic_loss_variant(SLIGHTLY_WRONG)
    checks = _checks(impl, problem)
    checks.pop("alg:2 (twin stack)")()
    for clause, run in checks.items():
        with pytest.raises(CheckFailure, match="float32 tolerance") as failure:
            run()
        assert failure.value.ratio > 10, (clause, str(failure.value))


def test_float64_loss_is_judged_at_the_float64_tolerances():
    """The project's loss computes in float64: it passes the same checks at the float64 tolerances, and no
    float32 calibration is made for it."""
    impl = critic_loss_variant(TORCH_LOSS)
    problem = _problems()[0]
    for run in _checks(impl, problem).values():
        run()
    assert getattr(impl, "_calibration", None) is None
