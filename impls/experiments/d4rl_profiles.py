"""The D4RL reproduction's profiles: where they live and how one is read.

A **profile** (``configs/d4rl/<profile>.yaml``, each value marked as the paper's or ours) says
which groups of runs to make -- Table 1's algorithms x tasks x seeds, the Fig. 3 and Fig. 10 α
and μ_Q sweeps, the entropy-optimiser comparison, a rate calibration -- with which data, how
many updates and how often to evaluate, and which claims the report decides. A profile may
``extends: <profile>``: it adds groups, datasets, claims and studies to the base's, whose runs
(and run files) it then shares.

The layer under the planner (:mod:`impls.experiments.d4rl_plan`), the report
(:mod:`impls.experiments.d4rl_report`, its index of profiles) and the driver
(:mod:`impls.experiments.d4rl`, which hands these names on).
"""

from __future__ import annotations

from pathlib import Path

from impls import resources

CONFIG_DIR = resources.config_dir()   # shipped in the wheel (impls.resources)
PROFILE_DIR = CONFIG_DIR / "d4rl"
TASK_CONFIG_DIR = CONFIG_DIR / "deep"
PROFILES = ("smoke", "quick", "sensitivity", "long", "full")
#: run-config keys a profile or group may set (everything else is an algorithm setting)
RUN_KEYS = ("steps", "eval_every", "eval_episodes", "log_every", "checkpoint_every", "framework",
            "divergence_stop", "divergence_q_factor")


def load_profile(name: str) -> dict:
    import yaml  # here, not at the top: pyyaml is the optional `reports` extra

    path = PROFILE_DIR / f"{name}.yaml"
    if not path.is_file():
        raise ValueError(f"unknown d4rl profile {name!r}; choose from "
                         f"{', '.join(sorted(p.stem for p in PROFILE_DIR.glob('*.yaml')))}")
    profile = yaml.safe_load(path.read_text())
    if profile.get("extends"):
        profile = _extend(load_profile(profile["extends"]), profile, path)
    profile["profile"] = name
    for key in ("groups", "datasets", "seeds", "steps"):
        if key not in profile:
            raise ValueError(f"{path}: missing required key {key!r}")
    return profile


#: profile keys whose entries an extending profile adds to (a mapping: by name; a list: appended)
MERGED_KEYS = ("groups", "datasets", "overrides", "claims", "sensitivity")


def _extend(base: dict, child: dict, path: Path) -> dict:
    """``extends: <profile>``: the base profile's every key, the child's top-level keys replacing
    them, except MERGED_KEYS, whose entries are added (a group or dataset the base already has is an
    error: an extension adds runs, it does not change the base's, so their run files stay shared)."""
    out = {**base, **{k: v for k, v in child.items() if k not in MERGED_KEYS and k != "extends"}}
    for key in MERGED_KEYS:
        mine, theirs = base.get(key), child.get(key)
        if theirs is None:
            continue
        if mine is None:
            out[key] = theirs
        elif isinstance(mine, list):
            out[key] = [*mine, *theirs]
        else:
            clash = sorted(set(mine) & set(theirs))
            if clash:
                raise ValueError(f"{path}: {key} {clash} already in profile {child['extends']!r}; an extending "
                                 "profile only adds entries (change the base profile instead)")
            out[key] = {**mine, **theirs}
    changed = [k for k in RUN_KEYS + ("seeds",) if k in child and child[k] != base.get(k)]
    if changed:
        raise ValueError(f"{path}: sets {changed}, which would change every run of profile {child['extends']!r}; "
                         "set them per group instead")
    return out
