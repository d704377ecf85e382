"""The critic-loss wrapping tells a loss that computes in float32 from one that computes in float64
(spec_tests/deep_variants.py: ``precision``), and its float32 yardstick -- the project's own loss computed
in float32 -- is the closed form up to float32 rounding and no closer."""

from __future__ import annotations

import numpy as np
import pytest

from spec_tests.deep_variants import critic_loss_variant

VARIANTS = "examples.deep_variants.critic_losses"


@pytest.mark.parametrize(("path", "precision"), [
    ("impls.torch_impl.deep.regularisers:cvp_critic_loss", "float64"),
    ("impls.jax_impl.deep.regularisers:cvp_critic_loss", "float64"),
    (f"{VARIANTS}:detached_target", "float64"),
    (f"{VARIANTS}:in_float32", "float32"),
    (f"{VARIANTS}:half_normaliser_in_float32", "float32"),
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
