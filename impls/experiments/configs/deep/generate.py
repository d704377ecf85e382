"""Write the per-task YAML configs of the deep agents (run once; the YAML files are committed).

    python -m impls.experiments.configs.deep.generate

CVP-SAC's α and μ_Q come from the paper's Table 4 as extracted into impls/paper/
table4_cvp_hyperparameters.csv; the baselines' per-task values are CORL's per-task yamls
(configs/offline/{cql,iql,td3_bc,bc}/<env>/<dataset>_v2.yaml in tinkoff-ai/CORL), summarised here:
  * CQL: identical for all 15 locomotion tasks (cql_alpha 10) except hopper-medium, which turns
    on normalize_reward;
  * CVP-SAC and naive SAC (CORL's CQL backbone; App. G: no tuning of the base algorithm): the same
    per-task base settings, i.e. CORL's per-task CQL yaml less its cql_* keys (``CORL_BASE``; erratum
    deep-base-per-task). Compared key by key with TrainConfig's defaults (CORL 6afec90, the same in
    every commit since 12a5fc1), the 15 yamls differ from them in normalize_reward (true for
    hopper-medium only), plus keys with no effect here: env and group (names), buffer_size 1e7
    (default 2e6; the buffer holds the whole dataset either way) and reward_scale 1.0 / reward_bias
    0.0 (TrainConfig's "AntMaze hacks" redefine the defaults as 5.0 / -1.0; used only with
    normalize_reward, and reward_normalization "corl" is that normalisation at scale 1, bias 0).
  * IQL: hopper-medium and hopper-medium-replay use the deterministic actor, normalize_reward and
    tau 0.001; hopper-medium-expert uses beta 6.0 and iql_tau 0.5; the rest use the defaults;
  * TD3+BC and BC: the defaults for every task (BC: frac 1.0, i.e. all the data).
"""

from __future__ import annotations

import csv
from pathlib import Path

from impls.resources import paper_file

HERE = Path(__file__).parent
ENVS = ("halfcheetah", "hopper", "walker2d")
KINDS = ("random", "medium", "medium-replay", "medium-expert", "expert")
CORL = "CORL configs/offline/{algo}/{env}/{kind}_v2.yaml"

#: CORL's per-task CQL settings that are not CQL's own (no cql_* key) and differ from TrainConfig's
#: defaults, as SAC-family settings: task -> {setting: (value, CORL key, CORL value)}
CORL_BASE: dict[str, dict[str, tuple[str, str, str]]] = {
    "hopper-medium": {"reward_normalization": ("corl", "normalize_reward", "true")},
}


def base_lines(env: str, kind: str) -> list[str]:
    """The cvp_sac / sac yaml lines of CORL_BASE for one task."""
    src = f"configs/offline/cql/{env}/{kind.replace('-', '_')}_v2.yaml"
    return [f"{setting}: {value}   # CORL: {key} {corl} in {src} (App. G: the base algorithm's settings)"
            for setting, (value, key, corl) in CORL_BASE.get(f"{env}-{kind}", {}).items()]


def table4() -> dict[str, tuple[str, str]]:
    with open(paper_file("table4_cvp_hyperparameters.csv")) as fh:
        return {row["Task"]: (row["alpha"], row["mu_Q"]) for row in csv.DictReader(fh)}


def write(algo: str, task: str, lines: list[str]) -> None:
    path = HERE / algo / f"{task}.yaml"
    path.parent.mkdir(exist_ok=True)
    path.write_text("\n".join(lines) + "\n")


def main() -> None:
    t4 = table4()
    for env in ENVS:
        for kind in KINDS:
            task = f"{env}-{kind}"
            src = CORL.format(algo="{algo}", env=env, kind=kind.replace("-", "_"))
            alpha, mu = t4[task]
            mu_yaml = "rp" if mu.strip().upper() == "RP" else str(float(mu))
            base = base_lines(env, kind)
            write("cvp_sac", task, [
                f"# CVP-SAC on {task} (D4RL v2). Everything not listed: SACConfig defaults (Table 3 / CORL).",
                f"alpha: {float(alpha)!r}{' ' * 8}# paper: Table 4",
                f"mu_q: {mu_yaml}{' ' * 10}# paper: Table 4 ({'RP = reward preprocessing, μ_Q = 0' if mu_yaml == 'rp' else 'μ_Q'})",
                *base])
            if base:
                header = (f"# naive offline SAC on {task}: CVP-SAC with α = 0 (SACConfig defaults and CORL's per-task "
                          "base settings).")
                write("sac", task, [header, *base])
            else:
                write("sac", task, [f"# naive offline SAC on {task}: CVP-SAC with α = 0 (SACConfig defaults).", "{}"])
            cql = [f"# CORL's CQL on {task}: " + src.format(algo="cql"),
                   "cql_alpha: 10.0        # CORL (cql_min_q_weight / cql_alpha 10 in every locomotion yaml)"]
            if task == "hopper-medium":
                cql.append("reward_normalization: corl   # CORL: normalize_reward true (only hopper-medium)")
            write("cql", task, cql)
            iql = [f"# CORL's IQL on {task}: " + src.format(algo="iql")]
            if task in ("hopper-medium", "hopper-medium-replay"):
                iql += ["deterministic_actor: true    # CORL: iql_deterministic true",
                        "reward_normalization: corl   # CORL: normalize_reward true",
                        "tau: 0.001                   # CORL"]
            elif task == "hopper-medium-expert":
                iql += ["temperature: 6.0   # CORL: beta 6.0", "expectile: 0.5     # CORL: iql_tau 0.5"]
            else:
                iql.append("{}")
            write("iql", task, iql)
            write("td3_bc", task, [f"# CORL's TD3+BC on {task}: " + src.format(algo="td3_bc")
                                   + " (defaults, α = 2.5)", "{}"])
            write("bc", task, [f"# CORL's BC on {task}: " + src.format(algo="bc") + " (frac 1.0: all data)", "{}"])


if __name__ == "__main__":
    main()
