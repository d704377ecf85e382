"""Deep CVP variants for ``cvp-audit --critic-loss``: critic losses written for networks (torch, jax)."""
