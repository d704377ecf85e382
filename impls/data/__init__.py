"""Datasets: the small GP-experiment datasets (``gp_datasets``: mountain car, maze)."""
