"""Exact-inference CVP (Alg. 1): the mountain-car and continuous-maze experiments.

    python -m impls.experiments.reproduce gp [--smoke]

Paper: Section 5.2, Appendix D (mountain car, lengthscale sweep of Fig. 6, naive TD3) and
Appendix F (continuous maze, Figs. 7b-d, 8a, 9b-d). Settings come from the YAML files in
``configs/`` (each value marked as the paper's or ours).

Every run is one JSON file (+ an .npz of arrays for the figures) under ``<out>/runs/``,
carrying its config, seed, framework, commit and wall time. A run whose file exists with
the same config is not repeated, so an interrupted reproduction resumes where it stopped.
Runs are planned and executed by :mod:`impls.experiments.runs` (the planner the D4RL
reproduction uses too): two local worker processes by default (one thread each: the machine
has two cores), or Ray (``--executor ray``). The figures and ``README.md`` are generated from the run files by :mod:`impls.experiments.gp_report`.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from impls import resources
from impls.common.actors import mlp_actor_numpy, mlp_init
from impls.common.deep_configs import build_configs
from impls.common.preprocess import prepare
from impls.common.run_files import RunDirectoryMismatch
from impls.common.stability import stability_scale
from impls.common.training import TrainingDiverged, train
from impls.data import loaders
from impls.experiments import gp_report, runs
from impls.experiments.td3_naive import train_td3_naive

CONFIG_DIR = resources.config_dir()          # the shipped experiment configs (importlib.resources)


def load_config(name: str, smoke: bool) -> dict:
    """A task's YAML config; ``smoke`` shrinks steps, seeds and grids to a minutes-long run."""
    import yaml  # here, not at the top: pyyaml is the optional `reports` extra

    cfg = yaml.safe_load((CONFIG_DIR / f"gp_{name}.yaml").read_text())
    if smoke:
        cfg.update(steps=10, seeds=[0], map_grid=[12, 12])
        if name == "mountain_car":
            cfg.update(td3_steps=200, sweep_kappas=[0.2, 1.0],
                       sensitivity={"experts": ["bang_bang", "proportional"], "actor_inputs": ["raw", "normalised"],
                                    "seeds": [0]})
            # the extended study's run kinds, tiny, in every smoke run (CI exercises them)
            # (two TD3 variants: one changes a training setting, one the data)
            cfg["full"] = {**cfg["full"], "in_every_profile": True, "sensitivity_seeds": [0], "bc_steps": 20,
                           "sweep_seeds": [0], "td3_seeds": [0], "td3_variant_seeds": [0],
                           "td3_variants": {name: {**v, "steps": 100} for name, v in cfg["full"]["td3_variants"].items()
                                            if name in ("width_64", "trajectories_8")}}
        else:
            cfg.update(action_grid=9)
            if "deep" in cfg:
                cfg["deep"] = {**cfg["deep"], "seeds": [0], "default_seeds": [0],
                               "common": {**cfg["deep"]["common"], "steps": 20, "log_every": 10, "eval_every": 20,
                                          "checkpoint_every": 20, "batch_size": 32}}
    return cfg


@dataclass(frozen=True)
class RunSpec:
    """One training run: what to train (kind), on what, with which framework and seed."""

    kind: str                      # "mc_cvp", "mc_td3" or "maze_cvp"
    framework: str                 # "torch" or "jax" (TD3: "torch")
    seed: int
    params: dict = field(default_factory=dict)  # kind-specific: kappa, dataset, steps, ...

    @property
    def run_id(self) -> str:
        extra = "_".join(f"{k}{v}" for k, v in sorted(self.params.items()) if k in ID_KEYS)
        return f"{self.kind}_{extra + '_' if extra else ''}{self.framework}_seed{self.seed}"

    def fingerprint(self, cfg: dict) -> str:
        """Identifies a run's inputs: its spec and the settings a run reads (not the plan's lists)."""
        used = {k: cfg[k] for k in RUN_KEYS if k in cfg}
        if self.kind == "mc_td3":                    # the TD3 update: the deep TD3 agent's
            used["td3_implementation"] = "deep_td3_agent"
        if self.kind in ("maze_cvp", "maze_deep"):   # the named dataset's definition (one place for it)
            from impls.data.gp_datasets import MAZE_DATASETS  # here: gp_datasets loads gymnasium (`envs` extra)

            used["maze_dataset"] = MAZE_DATASETS[self.params["dataset"]]
        if self.kind == "maze_deep":              # the deep agents' settings (App. F deep rows)
            deep = cfg["deep"]
            used["deep"] = {"common": deep["common"],
                            "per_algorithm": deep.get("per_algorithm", {}).get(self.params["algorithm"]),
                            "variant": deep.get("variants", {}).get(self.params.get("variant"))}
        blob = json.dumps({"spec": [self.kind, self.framework, self.seed, self.params], "cfg": used}, sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


#: run parameters that name a run (its file name)
ID_KEYS = ("kappa", "dataset", "expert", "actor_input", "actor_init", "algorithm", "variant")
#: config keys a single run reads; changing any other key (seed lists, sweep grids) reuses runs
RUN_KEYS = ("lengthscales", "kernel_variance", "mu_q", "sigma_r2", "gamma", "hidden", "steps", "lr",
            "n_trajectories", "dataset_seed", "n_eval_starts", "state_centre", "state_half_range", "map_grid",
            "max_episode_steps", "action_grid")


def plan(mc: dict, maze: dict, profile: str = "default") -> list[tuple[RunSpec, dict]]:
    """Every run of the experiment, with the config it depends on (duplicates merged).
    ``profile="default"`` is sized for 20 minutes on 2 cores: the GP rows at the paper's budgets (one
    seed a mountain-car sensitivity cell; the maze at ``default_seeds`` and the torch-jax agreement on
    ``default_agreement_datasets``),
    the deep maze rows at ``deep.default_seeds`` (with our configuration of the SAC rows), no naive TD3
    on the mountain car (``td3_seeds``: 50,000 full-batch updates, half an hour of one core). Runs
    come longest first (:func:`estimated_core_s`).
    ``profile="full"`` adds every seed of the deep rows and their sensitivity variants
    (deep.variants), and the mountain car's extended study (the ``full`` section of its config,
    naive TD3 included); its runs are the ones committed under reports/gp/runs."""
    main = {"expert": mc["expert"], "actor_input": mc["actor_input"]}
    runs: dict[str, tuple[RunSpec, dict]] = {}

    def add(spec: RunSpec, cfg: dict) -> None:
        if spec.run_id in runs:  # the same run requested twice: keep one, with maps if either wants them
            old = runs[spec.run_id][0]
            if spec.params.get("maps") and not old.params.get("maps"):
                runs[spec.run_id] = (spec, cfg)
            return
        runs[spec.run_id] = (spec, cfg)

    for seed in mc["seeds"]:
        add(RunSpec("mc_cvp", "torch", seed, {"kappa": 1.0, **main, "maps": seed == mc["agreement_seed"]}), mc)
    add(RunSpec("mc_cvp", "jax", mc["agreement_seed"], {"kappa": 1.0, **main, "maps": True}), mc)
    for expert in mc["sensitivity"]["experts"]:
        for actor_input in mc["sensitivity"]["actor_inputs"]:
            for seed in mc["sensitivity"]["seeds"]:
                add(RunSpec("mc_cvp", "torch", seed, {"kappa": 1.0, "expert": expert, "actor_input": actor_input,
                                                      "maps": False}), mc)
    for kappa in mc["sweep_kappas"]:
        for seed in mc["sweep_seeds"]:
            add(RunSpec("mc_cvp", "torch", seed, {"kappa": float(kappa), **main, "maps": kappa in (0.2, 6.0)}), mc)
    for seed in mc["td3_seeds"]:
        add(RunSpec("mc_td3", "torch", seed, {"steps": mc["td3_steps"], **main}), mc)
    full = mc.get("full", {})
    if full and (profile == "full" or full.get("in_every_profile")):
        for spec in _mc_extended_specs(mc, full):
            add(spec, mc)
    for dataset in maze["datasets"]:
        for seed in (maze["seeds"] if profile == "full" else maze.get("default_seeds", maze["seeds"])):
            add(RunSpec("maze_cvp", "torch", seed, {"dataset": dataset}), maze)
        if profile == "full" or dataset in maze.get("default_agreement_datasets", maze["datasets"]):
            add(RunSpec("maze_cvp", "jax", maze["agreement_seed"], {"dataset": dataset}), maze)
    deep = maze.get("deep")
    if deep:                                       # App. F deep rows (Figs. 7e-h, 8b-d), Alg. 2 agents
        # the default profile: deep.default_seeds, and of the variants only the claims table's
        # "our configuration" (entropy_study.our_configuration) and any marked in_default
        seeds = deep["seeds"] if profile == "full" else deep.get("default_seeds", deep["seeds"])
        for algorithm in deep["algorithms"]:
            for seed in seeds:
                add(RunSpec("maze_deep", "torch", seed, {"algorithm": algorithm, "dataset": deep["dataset"]}), maze)
        ours = deep.get("entropy_study", {}).get("our_configuration")
        in_default = {f"{alg}_{ours}" for alg in deep.get("entropy_study", {}).get("algorithms", [])} if ours else set()
        for variant, spec in deep.get("variants", {}).items():   # sensitivity: profile full (every seed)
            if profile != "full" and not (spec.get("in_default") or variant in in_default):
                continue
            for seed in (spec.get("seeds", deep["seeds"]) if profile == "full" else seeds):
                add(RunSpec("maze_deep", "torch", seed, {"algorithm": spec["algorithm"], "dataset": deep["dataset"],
                                                         "variant": variant}), maze)
    # the longest runs first (longest-processing-time order): with a pool of workers the last runs to
    # start are short ones, so that no worker trains alone at the end
    return sorted(runs.values(), key=lambda r: -estimated_core_s(*r))


#: seconds of one core per update of the deep maze agents (batch 100, 3 x 256; AMD EPYC, AVX2, one
#: thread, 2026-12-20): the planner's order and the ETA, nothing else
MAZE_DEEP_S_PER_UPDATE = {"cvp_sac": 0.175, "cvp_td3": 0.090, "sac": 0.031, "td3": 0.014}


def maze_deep_settings(spec: RunSpec, cfg: dict) -> dict:
    """A deep maze run's settings: the maze config's common deep settings, then its algorithm's
    (``per_algorithm``), then its variant's overrides."""
    deep = cfg["deep"]
    variant = deep.get("variants", {}).get(spec.params.get("variant"), {})
    return {**deep["common"], **deep.get("per_algorithm", {}).get(spec.params["algorithm"], {}),
            **variant.get("overrides", {})}


def estimated_core_s(spec: RunSpec, cfg: dict) -> float:
    """A run's rough wall time on one core (measured on this project's 2-core machine), for the
    order runs start in and the ETA."""
    if spec.kind == "mc_td3":
        return 0.035 * spec.params["steps"]                          # full batch, 50,000 updates: ~30 min
    if spec.kind == "maze_deep":
        steps = int(maze_deep_settings(spec, cfg)["steps"])
        return MAZE_DEEP_S_PER_UPDATE.get(spec.params["algorithm"], 0.175) * steps
    # Alg. 1 rows: a jax agreement run also trains torch twice (the run and its rounding control)
    base = {"mc_cvp": 27.0, "maze_cvp": 55.0 if spec.params.get("dataset") == "all_directions" else 12.0}[spec.kind]
    return base * (3.0 if spec.framework == "jax" else 1.0)


def _mc_extended_specs(mc: dict, full: dict) -> list[RunSpec]:
    """The mountain car's extended sensitivity study (profile full): actor initialisation x expert x
    actor input, the lengthscale sweep with seeds under both input scalings, and naive TD3 with seeds
    and with one App. D setting changed at a time."""
    main = {"expert": mc["expert"], "actor_input": mc["actor_input"]}
    specs = []
    for actor_init in full["actor_inits"]:
        if actor_init not in ("random", "bc"):
            raise ValueError(f"unknown actor_init {actor_init!r} in full.actor_inits; use 'random' or 'bc'")
        # random: the params of the default runs (so those are reused); bc: the warm start's settings too
        init = {"actor_init": "bc", "bc_steps": full["bc_steps"], "bc_lr": full["bc_lr"]} if actor_init == "bc" else {}
        for expert in mc["sensitivity"]["experts"]:
            for actor_input in mc["sensitivity"]["actor_inputs"]:
                for seed in full["sensitivity_seeds"]:
                    specs.append(RunSpec("mc_cvp", "torch", seed, {"kappa": 1.0, "expert": expert,
                                                                   "actor_input": actor_input, "maps": False, **init}))
    for actor_input in full["sweep_actor_inputs"]:
        for kappa in mc["sweep_kappas"]:
            for seed in full["sweep_seeds"]:
                specs.append(RunSpec("mc_cvp", "torch", seed, {"kappa": float(kappa), "expert": mc["expert"],
                                                               "actor_input": actor_input, "maps": False}))
    for seed in full["td3_seeds"]:
        specs.append(RunSpec("mc_td3", "torch", seed, {"steps": mc["td3_steps"], **main}))
    for name, variant in full["td3_variants"].items():
        unknown = set(variant) - {"steps", "overrides", "n_trajectories"}
        if unknown:
            raise ValueError(f"td3 variant {name!r}: unknown keys {sorted(unknown)}; use steps, overrides, n_trajectories")
        params = {"steps": int(variant["steps"]), **main, "variant": name, "td3": dict(variant.get("overrides", {}))}
        if "n_trajectories" in variant:
            params["n_trajectories"] = int(variant["n_trajectories"])
        for seed in full["td3_variant_seeds"]:
            specs.append(RunSpec("mc_td3", "torch", seed, params))
    return specs


def actor_input_transform(cfg: dict, actor_input: str):
    """The map from mountain-car states to what the actor sees, and the lengthscale scale.

    "raw": the states as they are (paper-literal). "normalised": (s - centre) / half_range;
    the GP then gets lengthscales ℓ / half_range, so the kernel -- and the posterior for a
    given actor function -- is unchanged; only the actor's input scaling differs.
    """
    if actor_input == "raw":
        return (lambda s: np.asarray(s, dtype=float)), np.ones(2)
    if actor_input == "normalised":
        centre, half = np.asarray(cfg["state_centre"], float), np.asarray(cfg["state_half_range"], float)
        return (lambda s: (np.asarray(s, dtype=float) - centre) / half), half
    raise ValueError(f"unknown actor_input {actor_input!r}; use 'raw' or 'normalised'")


# ----------------------------------------------------------------------------- workers

def _alg1_module(framework: str):
    if framework == "torch":
        import torch  # here, not at the top: torch and jax are optional extras; a run loads the one it names

        torch.set_num_threads(1)
        from impls.torch_impl import alg1  # here: loads torch (optional)
    elif framework == "jax":
        from impls.jax_impl import alg1  # here: loads jax (optional)
    else:
        raise ValueError(f"unknown framework {framework!r}; use 'torch' or 'jax'")
    return alg1


def _train_cvp(spec: RunSpec, cfg: dict, data, lengthscales, framework: str | None = None,
               init_perturbation: float = 0.0, init_params=None) -> tuple:
    alg1 = _alg1_module(framework or spec.framework)
    S, A, R, S2, T = data.arrays()
    config = alg1.Alg1Config(lengthscales=tuple(lengthscales), gamma=cfg["gamma"], kernel_variance=cfg["kernel_variance"],
                             mu_q=cfg["mu_q"], sigma_r2=cfg["sigma_r2"], hidden=tuple(cfg["hidden"]),
                             steps=cfg["steps"], lr=cfg["lr"], seed=spec.seed)
    init = init_params
    if init is None:
        init = mlp_init(np.random.default_rng(spec.seed), (S.shape[1], *cfg["hidden"], A.shape[1]))
    if init_perturbation:
        noise = np.random.default_rng(12345)
        init = [(W + init_perturbation * noise.standard_normal(W.shape), b) for W, b in init]
    result = alg1.train_alg1(S, A, R, S2, T, config, init_params=init)

    def posterior(query_states, query_actions=None, params=None):
        return alg1.posterior_mean_std(result.params if params is None else params, S, A, R, S2, T,
                                       query_states, query_actions, config)

    return alg1, config, result, posterior


#: size of the weight perturbation of the rounding control (float64 rounding is ~1e-16 relative)
ROUNDING_CONTROL = 1e-12


def _compare(result_a, posterior_a, result_b, posterior_b, S) -> dict:
    dJ = np.abs(np.asarray(result_a.objective_history) - np.asarray(result_b.objective_history))
    over = np.flatnonzero(dJ > 1e-8)
    learned = np.abs(posterior_a(S)[0] - posterior_b(S)[0])
    return {"objective_max_abs_diff": float(dJ.max()),
            "objective_first_step_diff_gt_1e-8": int(over[0]) if len(over) else None,
            "objective_diff_first_50_steps": float(dJ[:50].max()),
            "learned_values_max_abs": float(learned.max()), "learned_values_median_abs": float(np.median(learned)),
            "learned_values_p95_abs": float(np.quantile(learned, 0.95)), "n_values": len(learned)}


def _framework_agreement(spec: RunSpec, cfg: dict, data, lengthscales, result, posterior) -> dict:
    """For a jax run: train torch from the same initial weights in this process and compare.

    Three levels: (1) Eq. 3 for the same actor -- torch's learned actor evaluated by both
    frameworks' posterior; (2) the objective J step by step; (3) the learned values at the
    dataset states after the full run. A rounding control -- torch against torch started
    from weights perturbed by 1e-12 -- shows how far rounding alone moves a full run.
    """
    _, _, t_result, t_posterior = _train_cvp(spec, cfg, data, lengthscales, framework="torch")
    _, _, c_result, c_posterior = _train_cvp(spec, cfg, data, lengthscales, framework="torch",
                                             init_perturbation=ROUNDING_CONTROL)
    S = data.states
    same_actor = np.abs(posterior(S, params=t_result.params)[0] - t_posterior(S)[0])
    return {"same_actor_eq3_max_abs": float(same_actor.max()),
            **_compare(result, posterior, t_result, t_posterior, S),
            "rounding_control": {"perturbation": ROUNDING_CONTROL,
                                 **_compare(t_result, t_posterior, c_result, c_posterior, S)},
            "torch_train_wall_s": float(t_result.wall_time_s)}


def _mc_cvp(spec: RunSpec, cfg: dict) -> tuple[dict, dict]:
    # here, not at the top: gp_datasets and impls.envs load gymnasium (the optional `envs` extra)
    from impls.data.gp_datasets import TransitionDataset, mountain_car_expert_dataset
    from impls.envs import mountain_car as mc

    raw = mountain_car_expert_dataset(cfg["n_trajectories"], cfg["dataset_seed"], spec.params["expert"])
    to_input, scale = actor_input_transform(cfg, spec.params["actor_input"])
    data = TransitionDataset(to_input(raw.states), raw.actions, raw.rewards, to_input(raw.next_states), raw.terminals)
    kappa = spec.params["kappa"]
    ell = [cfg["lengthscales"][0] * kappa / scale[0], cfg["lengthscales"][1] * kappa / scale[1], cfg["lengthscales"][2]]
    init, warm = _mc_actor_init(spec, cfg, data, raw)
    alg1, _config, result, posterior = _train_cvp(spec, cfg, data, ell, init_params=init)
    policy = lambda s: alg1.act(result.params, to_input(s))  # noqa: E731  (environment states in)
    ro = mc.rollout(policy, mc.uniform_start_states(cfg["n_eval_starts"]))
    data_mean, data_std = posterior(data.states)
    if spec.framework == "jax":
        agreement = _framework_agreement(spec, cfg, data, ell, result, posterior)
    record = {"reached_goal": int(ro.reached_goal.sum()), "n_starts": int(ro.n),
              "steps_to_goal": ro.steps_to_goal.tolist(), "objective_final": float(result.objective_history[-1]),
              "objective_history": result.objective_history[:: max(1, len(result.objective_history) // 50)].tolist(),
              "train_wall_s": float(result.wall_time_s), "n_transitions": len(data),
              "lengthscales_env_units": [ell[0] * scale[0], ell[1] * scale[1], ell[2]],
              "dataset_trajectory_lengths": raw.metadata["trajectory_lengths"].tolist(),
              "action_sign_agreement": float(np.mean(np.sign(policy(raw.states)[:, 0]) == np.sign(raw.actions[:, 0])))}
    if spec.framework == "jax":
        record["agreement_with_torch"] = agreement
    record.update(warm)
    arrays = {"data_values": data_mean, "data_std": data_std, "rollout_states": ro.states.astype(np.float32),
              "rollout_lengths": ro.lengths, "dataset_states": raw.states}
    if spec.params.get("maps"):
        nx, nv = cfg["map_grid"]
        xs, vs = np.linspace(-1.2, 0.6, nx), np.linspace(-0.07, 0.07, nv)
        grid = np.stack(np.meshgrid(xs, vs, indexing="ij"), -1).reshape(-1, 2)
        mean, std = posterior(to_input(grid))
        arrays.update(map_x=xs, map_v=vs, value_map=mean.reshape(nx, nv), std_map=std.reshape(nx, nv),
                      policy_map=policy(grid).reshape(nx, nv))
    return record, arrays


def _mc_actor_init(spec: RunSpec, cfg: dict, data, raw) -> tuple[list | None, dict]:
    """The initial actor of a mountain-car run: None (Alg. 1's mlp_init from the seed) for
    actor_init "random"; for "bc", those same weights first fitted to the dataset's actions
    (impls.torch_impl.bc_warm_start). Returns (init_params, what to record of the warm start)."""
    actor_init = spec.params.get("actor_init", "random")
    if actor_init == "random":
        return None, {"actor_init": "random"}
    if actor_init != "bc" or spec.framework != "torch":
        raise ValueError(f"actor_init {actor_init!r} with framework {spec.framework!r}: use 'random', or 'bc' with torch")
    from impls.torch_impl.bc_warm_start import fit_actor_to_actions  # here, not at the top: torch (optional)

    start = mlp_init(np.random.default_rng(spec.seed), (data.states.shape[1], *cfg["hidden"], data.actions.shape[1]))
    params, mse = fit_actor_to_actions(start, data.states, data.actions, steps=spec.params["bc_steps"],
                                       lr=spec.params["bc_lr"])
    fitted = mlp_actor_numpy(params, data.states)
    return params, {"actor_init": "bc", "bc_mse_first": float(mse[0]),
                    "bc_mse_last": float(np.mean(np.sum((fitted - data.actions) ** 2, axis=1))),
                    "bc_action_sign_agreement": float(np.mean(np.sign(fitted[:, 0]) == np.sign(raw.actions[:, 0])))}


def _mc_td3(spec: RunSpec, cfg: dict, work_dir: Path) -> tuple[dict, dict]:
    """App. D's naive TD3: the deep TD3 agent in App. D's configuration (impls.experiments.td3_naive)."""
    # here, not at the top: gp_datasets and impls.envs load gymnasium (the optional `envs` extra)
    from impls.data.gp_datasets import mountain_car_expert_dataset
    from impls.envs import mountain_car as mc

    n_trajectories = spec.params.get("n_trajectories", cfg["n_trajectories"])   # a variant may use more data
    data = mountain_car_expert_dataset(n_trajectories, cfg["dataset_seed"], spec.params["expert"])
    to_input, _ = actor_input_transform(cfg, spec.params["actor_input"])   # the same inputs CVP's actor sees
    S, A, R, S2, T = data.arrays()
    overrides = dict(spec.params.get("td3", {}))           # a variant's App. D setting changed
    train_dir = work_dir / spec.run_id
    try:
        result = train_td3_naive(to_input(S), A, R, to_input(S2), T, gamma=cfg["gamma"], steps=spec.params["steps"],
                                 seed=spec.seed, out_dir=train_dir, num_threads=1,
                                 checkpoint_every=max(1, min(5_000, spec.params["steps"])), **overrides)
    except ValueError as err:       # the planner's scratch directory of an older version of this run
        if "other settings" not in str(err):
            raise
        shutil.rmtree(train_dir)
        result = train_td3_naive(to_input(S), A, R, to_input(S2), T, gamma=cfg["gamma"], steps=spec.params["steps"],
                                 seed=spec.seed, out_dir=train_dir, num_threads=1,
                                 checkpoint_every=max(1, min(5_000, spec.params["steps"])), **overrides)
    policy = lambda s: result.policy(to_input(s))  # noqa: E731
    ro = mc.rollout(policy, mc.uniform_start_states(cfg["n_eval_starts"]))
    hist = {k: np.asarray(v, dtype=float) for k, v in result.history.items()}
    record = {"reached_goal": int(ro.reached_goal.sum()), "n_starts": int(ro.n),
              "steps_to_goal": ro.steps_to_goal.tolist(), "train_wall_s": float(result.wall_time_s),
              "critic_loss_first": float(hist["critic_loss"][0]), "critic_loss_last": float(hist["critic_loss"][-1]),
              "critic_loss_max": float(hist["critic_loss"].max()), "q_mean_last": float(hist["q_mean"][-1]),
              "q_mean_max": float(np.abs(hist["q_mean"]).max()), "n_transitions": len(data),
              "n_trajectories": int(n_trajectories), "td3_settings": result.config,
              "td3_implementation": "impls.torch_impl.deep.td3.TD3Agent (NaiveTD3Config, full batch)"}
    for key in ("q_abs_data", "q_abs_policy"):
        record[f"{key}_first"], record[f"{key}_last"] = float(hist[key][0]), float(hist[key][-1])
        record[f"{key}_max"] = float(hist[key].max())
    arrays = {"rollout_states": ro.states.astype(np.float32), "rollout_lengths": ro.lengths,
              **{f"history_{k}": v for k, v in hist.items()}}
    nx, nv = cfg["map_grid"]
    grid = np.stack(np.meshgrid(np.linspace(-1.2, 0.6, nx), np.linspace(-0.07, 0.07, nv), indexing="ij"), -1).reshape(-1, 2)
    arrays["policy_map"] = policy(grid).reshape(nx, nv)
    return record, arrays


def _maze_cvp(spec: RunSpec, cfg: dict) -> tuple[dict, dict]:
    # here, not at the top: gp_datasets and impls.envs load gymnasium (the optional `envs` extra)
    from impls.data.gp_datasets import maze_dataset, maze_grid_states
    from impls.envs import maze

    data = maze_dataset(spec.params["dataset"])
    alg1, _config, result, posterior = _train_cvp(spec, cfg, data, cfg["lengthscales"])
    policy = lambda s: alg1.act(result.params, s)  # noqa: E731
    grid_states = maze_grid_states()
    starts = grid_states[~maze.in_goal(grid_states)]            # the 75 data states above the goal
    ro = maze.rollout(policy, starts, max_steps=cfg["max_episode_steps"])
    support = maze.support_fraction(ro)
    default = maze.rollout(policy, np.asarray([maze.DEFAULT_START]), max_steps=cfg["max_episode_steps"])

    # hanging states: next states outside the data's support that do not end the episode
    S2, T = data.next_states, data.terminals.astype(bool)
    hanging = S2[~data.metadata["next_in_support"] & ~T]
    hanging = np.unique(np.round(hanging, 10), axis=0) if len(hanging) else hanging
    record = {"dataset": spec.params["dataset"], "n_transitions": len(data),
              "reached_goal": int(ro.reached_goal.sum()), "n_starts": int(ro.n),
              "support_fraction_mean": float(support.mean()), "support_fraction_min": float(support.min()),
              "default_start": list(maze.DEFAULT_START), "default_reached_goal": bool(default.reached_goal[0]),
              "default_steps": int(default.lengths[0]), "default_support_fraction": float(maze.support_fraction(default)[0]),
              "objective_final": float(result.objective_history[-1]), "train_wall_s": float(result.wall_time_s)}
    if spec.framework == "jax":
        record["agreement_with_torch"] = _framework_agreement(spec, cfg, data, cfg["lengthscales"], result, posterior)
    data_mean, data_std = posterior(data.states)
    arrays = {"data_values": data_mean, "data_std": data_std, "dataset_states": data.states,
              "rollout_states": ro.states.astype(np.float32), "rollout_lengths": ro.lengths,
              "default_rollout": default.states[0].astype(np.float32)}
    if len(hanging):
        _, h_std = posterior(hanging)
        ratio = h_std / np.sqrt(cfg["kernel_variance"])
        record.update(hanging_n=len(hanging), hanging_std_ratio_mean=float(ratio.mean()),
                      hanging_std_ratio_min=float(ratio.min()), hanging_std_ratio_max=float(ratio.max()))
        far = np.array([[-3.0, 5.0], [6.0, -3.0], [8.0, 8.0]])   # states nowhere near any data
        record["far_std_ratio_mean"] = float((posterior(far)[1] / np.sqrt(cfg["kernel_variance"])).mean())
        arrays["hanging_states"] = hanging
    nx, ny = cfg["map_grid"]
    xs, ys = np.linspace(-0.5, 3.5, nx), np.linspace(-0.5, 2.5, ny)
    grid = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)
    mean, std = posterior(grid)
    arrays.update(map_x=xs, map_y=ys, value_map=mean.reshape(nx, ny), std_map=std.reshape(nx, ny),
                  policy_map=policy(grid).reshape(nx, ny, 2))
    # Fig. 8a: the action-value map at state (2.5, 1.1)
    na = cfg["action_grid"]
    acts = np.linspace(-1, 1, na)
    aa = np.stack(np.meshgrid(acts, acts, indexing="ij"), -1).reshape(-1, 2)
    s_probe = np.tile([[2.5, 1.1]], (len(aa), 1))
    q_probe, _ = posterior(s_probe, aa)
    learned = policy(np.array([[2.5, 1.1]]))[0]
    best = aa[int(np.argmax(q_probe))]
    record.update(probe_state=[2.5, 1.1], probe_learned_action=learned.tolist(), probe_greedy_action=best.tolist(),
                  probe_dataset_action=[0.0, -0.6])
    arrays.update(action_axis=acts, action_value_map=q_probe.reshape(na, na))
    return record, arrays


#: the probe state of Figs. 8a-d (a dataset state; App. F's dataset action there is (0, -0.6))
PROBE_STATE = (2.5, 1.1)


def maze_deep_evaluation(agent, max_steps: int) -> dict:
    """What the deep rows report of an agent at one point of its training: its deterministic policy
    rolled out from the 75 data states above the goal (how many reach the goal, the mean share of
    steps that depart from the support) and its action at the probe state (2.5, 1.1)."""
    from impls.envs import maze  # here, not at the top: impls.envs loads gymnasium (the optional `envs` extra)

    ro = maze.rollout(agent.act, maze_grid_states_above_goal(), max_steps=max_steps)
    support = maze.support_fraction(ro)
    probe = agent.act(np.array([PROBE_STATE]))[0]
    return {"reached_goal": int(ro.reached_goal.sum()), "n_starts": int(ro.n),
            "support_fraction_mean": float(support.mean()), "support_fraction_min": float(support.min()),
            "probe_action_x": float(probe[0]), "probe_action_y": float(probe[1])}


def _maze_deep(spec: RunSpec, cfg: dict, work_dir: Path) -> tuple[dict, dict]:
    """App. F deep rows: an Alg. 2 agent (CVP-SAC / CVP-TD3) or its naive counterpart (α = 0) trained
    on the named maze dataset (the GP rows' arrays) with the deep trainer (impls.common.training);
    evaluated (rollouts from the 75 data states, action at (2.5, 1.1)) every ``eval_every`` updates."""
    from impls.envs import maze  # here, not at the top: impls.envs loads gymnasium (the optional `envs` extra)

    algorithm = spec.params["algorithm"]
    settings = {**maze_deep_settings(spec, cfg), "seed": spec.seed, "progress": False, "num_threads": 1,
                "eval_episodes": 0}
    algo_cfg, run_cfg = build_configs(algorithm, {}, {k: (v if isinstance(v, str) else json.dumps(v))
                                                      for k, v in settings.items()})
    data = loaders.load_dataset(f"maze/{spec.params['dataset']}")        # the GP rows' arrays (gp_datasets.MAZE_DATASETS)
    evaluator = lambda ag: maze_deep_evaluation(ag, cfg["max_episode_steps"])  # noqa: E731
    diverged, train_wall, evals = None, None, []
    try:
        try:
            result = train(algorithm, algo_cfg, run_cfg, data, work_dir / spec.run_id, echo=lambda m: None,
                           evaluator=evaluator)
        except RunDirectoryMismatch:   # the planner's scratch directory of an older version of this run
            shutil.rmtree(work_dir / spec.run_id)
            result = train(algorithm, algo_cfg, run_cfg, data, work_dir / spec.run_id, echo=lambda m: None,
                           evaluator=evaluator)
        agent, train_wall, evals = result.agent, float(result.wall_s), list(result.evals)
    except TrainingDiverged as err:                     # a finding, not a failure: record it
        diverged = str(err)
        # here, not at the top: torch is an optional extra (the maze's deep rows train with it)
        import torch

        from impls.torch_impl.deep.agents import make_agent

        agent = make_agent(algorithm, algo_cfg, prepare(data, algo_cfg), spec.seed, run_cfg.steps)
        checkpoint = work_dir / spec.run_id / "checkpoint.pt"
        if checkpoint.exists():                         # the last weights before the divergence
            ck = torch.load(checkpoint, weights_only=False)
            agent.load_state_dict(ck["agent"])
            evals = list(ck.get("evals", []))
        else:                                           # it diverged before the first checkpoint
            diverged += " (before the first checkpoint: the evaluation is of the initial weights)"
    final = evaluator(agent)
    metrics = [json.loads(x) for x in (work_dir / spec.run_id / "metrics.jsonl").read_text().splitlines()]
    train_recs = [m for m in metrics if m["kind"] == "train"]
    train_keys = sorted({k for m in train_recs for k in m if k.startswith("train/")})
    record = {"algorithm": algorithm, "dataset": spec.params["dataset"], "n_transitions": len(data),
              # the trainer's diagnostics every log_every updates, and the data's scale: what
              # impls.common.stability's verdict reads (cvp-tune-alpha on the maze)
              "diagnostics": {"step": [m["step"] for m in train_recs],
                              **{k[len("train/"):]: [m.get(k) for m in train_recs] for k in train_keys}},
              "stability_scale": stability_scale(prepare(data, algo_cfg), algo_cfg.gamma),
              "reached_goal": final["reached_goal"], "n_starts": final["n_starts"],
              "support_fraction_mean": final["support_fraction_mean"],
              "support_fraction_min": final["support_fraction_min"],
              "steps": run_cfg.steps, "diverged": diverged, "settings": settings,
              "q1_mean_last": train_recs[-1]["train/q1_mean"] if train_recs else None,
              "q1_max_last": train_recs[-1]["train/q1_max"] if train_recs else None,
              "train_wall_s": train_wall,
              # the curve: every eval_every updates (and the last); the final row is the last entry
              "evals": [{k: ev[k] for k in ("step", "reached_goal", "support_fraction_mean", "probe_action_x",
                                            "probe_action_y")} for ev in evals]}
    if "train/entropy_coef" in (train_recs[-1] if train_recs else {}):
        record.update(entropy_coef_first=train_recs[0]["train/entropy_coef"],
                      entropy_coef_last=train_recs[-1]["train/entropy_coef"],
                      entropy_coef_min=min(m["train/entropy_coef"] for m in train_recs),
                      entropy_coef_max=max(m["train/entropy_coef"] for m in train_recs),
                      log_pi_last=train_recs[-1]["train/log_pi"])
    nx, ny = cfg["map_grid"]
    xs, ys = np.linspace(-0.5, 3.5, nx), np.linspace(-0.5, 2.5, ny)
    grid = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)
    pol = agent.act(grid)
    starts = maze_grid_states_above_goal()
    ro = maze.rollout(agent.act, starts, max_steps=cfg["max_episode_steps"])
    arrays = {"map_x": xs, "map_y": ys, "policy_map": pol.reshape(nx, ny, 2),
              "value_map": agent.q_values(grid, pol).reshape(nx, ny), "dataset_states": data.observations,
              "rollout_states": ro.states.astype(np.float32), "rollout_lengths": ro.lengths,
              "history_step": np.array([m["step"] for m in train_recs]),
              "history_q1_mean": np.array([m["train/q1_mean"] for m in train_recs]),
              "history_qf1_loss": np.array([m["train/qf1_loss"] for m in train_recs])}
    if "entropy_coef_last" in record:
        arrays.update(history_entropy_coef=np.array([m["train/entropy_coef"] for m in train_recs]),
                      history_log_pi=np.array([m["train/log_pi"] for m in train_recs]))
    na = cfg["action_grid"]                                  # Figs. 8b-d: Q((2.5, 1.1), a)
    acts = np.linspace(-1, 1, na)
    aa = np.stack(np.meshgrid(acts, acts, indexing="ij"), -1).reshape(-1, 2)
    q_probe = agent.q_values(np.tile([PROBE_STATE], (len(aa), 1)), aa)
    record.update(probe_state=list(PROBE_STATE), probe_learned_action=[final["probe_action_x"], final["probe_action_y"]],
                  probe_greedy_action=aa[int(np.argmax(q_probe))].tolist(), probe_dataset_action=[0.0, -0.6])
    arrays.update(action_axis=acts, action_value_map=q_probe.reshape(na, na))
    return record, arrays


def maze_grid_states_above_goal() -> np.ndarray:
    """The 75 data states of the strip above the goal: every maze row's start states."""
    # here, not at the top: gp_datasets and impls.envs load gymnasium (the optional `envs` extra)
    from impls.data.gp_datasets import maze_grid_states
    from impls.envs import maze

    grid_states = maze_grid_states()
    return grid_states[~maze.in_goal(grid_states)]


def execute_run(spec: RunSpec, cfg: dict, work_dir: Path) -> tuple[dict, dict]:
    """Train and evaluate one run (in a worker process): its record and arrays (runs.execute writes them)."""
    work_dir.mkdir(parents=True, exist_ok=True)
    if spec.kind == "mc_cvp":
        record, arrays = _mc_cvp(spec, cfg)
    elif spec.kind == "mc_td3":
        record, arrays = _mc_td3(spec, cfg, work_dir)
    elif spec.kind == "maze_cvp":
        record, arrays = _maze_cvp(spec, cfg)
    elif spec.kind == "maze_deep":
        record, arrays = _maze_deep(spec, cfg, work_dir)
    else:
        raise ValueError(f"unknown run kind {spec.kind!r}")
    record.update(kind=spec.kind, framework=spec.framework, seed=spec.seed, params=spec.params, config=cfg)
    return record, arrays


def as_run(spec: RunSpec, cfg: dict) -> runs.Run:
    """The planner's view of a GP run (impls.experiments.runs)."""
    return runs.Run(spec.run_id, spec.fingerprint(cfg), "impls.experiments.gp:execute_run", (spec, cfg),
                    cost=estimated_core_s(spec, cfg))


def run(out_dir: Path, smoke: bool = False, workers: int = 2, profile: str = "default",
        executor: str = "local", address: str | None = None, only: list[str] | None = None,
        report_only: bool = False, plan_only: bool = False) -> None:
    """Run (or resume) every run of the experiment, then write the figures and the report.
    ``only``: shell patterns of run ids; the planned runs matching none of them are not run
    (the report still reads every run file there is). ``report_only``: run nothing, write the
    report from the run files present. ``plan_only``: refused here -- the plan alone is
    :func:`impls.experiments.gp_plan.run`'s (``reproduce gp --plan-only``)."""
    out_dir = Path(out_dir)
    runs_dir = out_dir / "runs"
    mc, maze = load_config("mountain_car", smoke), load_config("maze", smoke)
    specs = plan(mc, maze, profile)
    planned = [as_run(spec, cfg) for spec, cfg in specs]
    if only:
        planned = runs.select(planned, only, label="gp", profile=profile, hint=f"see {runs_dir}",
                              echo=lambda m: print(m, flush=True))
    if plan_only:
        raise ValueError("gp.run trains; for the plan alone call impls.experiments.gp_plan.run "
                         "(what `reproduce gp --plan-only` does)")
    failures = [] if report_only else runs.execute_plan(
        planned, runs_dir, runs.make_executor(executor, workers=workers, address=address),
        label="gp", echo=lambda m: print(m, flush=True))
    gp_report.write(out_dir, mc, maze, {p: plan(mc, maze, p) for p in ("default", "full")}, smoke=smoke)
    if failures:
        raise RuntimeError(f"{len(failures)} run(s) failed (the others are saved; rerun to resume): {failures}")
