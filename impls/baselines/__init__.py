"""Baselines the paper compares against (``td3_naive``: TD3 on the offline data as replay buffer, App. D)."""
