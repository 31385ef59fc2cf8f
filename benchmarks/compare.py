"""SIPO against its baselines and ablations under one driver and one budget (paper Tables 1 and 5, issue 13).

Every method trains its population through the same :func:`rllib_sipo.population.driver.train_population`
(iterative learning: M policies one after another, each constrained by the archives of the earlier
ones), with the same env-step budget per policy on a task, the same seeds and the same scoring, so the
rows of the table differ only by the method. Methods come from :data:`METHODS`: each names, per task, a
tuned example and an overlay of config values on it. A method whose tuned example or config values do
not exist on a checkout is listed as pending and skipped; it runs as soon as its YAML and
settings exist. PBT (``pbt_members``) and DvD (PBT's joint population) go through the same
driver, which trains its M policies jointly in one trial (M x the per-policy budget, so the same total
env steps) and archives each member (:class:`~rllib_sipo.population.joint_training.JointTraining`); so does
SMERL (``smerl_latents``), whose one latent-conditioned policy is archived once per latent.

Tasks (:data:`TASKS`):

- ``navigation``: Navigation2D with N_L = 4 landmarks (Sec. 4.1, Table 1), M = 4 policies. Each seed
  has its own landmark layout (``env_config.layout_seed = seed``) and base seed ``1000 * seed``, as in
  ``benchmarks/landmarks.py``. A policy's strategy is the landmark its archive episodes
  (``archive_episodes`` stochastic rollouts of the final policy) end on most often
  (:mod:`rllib_sipo.evaluation.archive_landmarks`); success rate = the fraction of those episodes that
  end on a landmark.
- ``cooperative``: CooperativeLandmarks (2 agents, 3 landmarks; 6 optimal assignments), M = 3 policies,
  from ``tuned_examples/cooperative_landmarks_wd.yaml`` (final global state, ``delta``/``alpha`` on auto), with
  ``layout_seed = seed``. A policy's strategy is the landmark assignment its greedy evaluation episodes
  (:func:`rllib_sipo.evaluation.rollouts.evaluate_population`, 10 per policy) end in most often (none
  if in that outcome some agent covers no landmark);
  success rate = the fraction of those episodes in which every agent covers a landmark.

Reported per task and method: distinct strategies over the population, mean (std over seeds, ddof 0)
and every seed's value with its policies' strategies; success rate (mean over the population's
policies and the seeds); env steps per policy; wall time per population (the manifest's per-policy
wall times summed: training plus archive collection). Every seed is reported, not a selection.

    python benchmarks/compare.py                                  # everything: 2 tasks, 6 seeds
    python benchmarks/compare.py --tasks navigation --methods sipo-wd fix-l filter --seeds 0 1 2
    python benchmarks/compare.py --steps 80000 --out runs/compare     # a smaller budget per policy
    python benchmarks/compare.py --seeds 0 --policies 2 --steps 400 --batch 200   # a smoke run (seconds per population)
    python benchmarks/compare.py --tasks cooperative --finished-only   # score what has finished, train nothing

Resumable: the driver's manifest skips finished populations (rerun the same command); changing
``--steps`` for a finished run directory is refused by the driver. Writes ``compare.md``,
``compare.csv`` and ``compare_per_seed.csv`` into ``--out``; ``--record NAME`` also keeps the rows and their
provenance for the manual's results page (:mod:`benchmarks.results_record`).
"""

from __future__ import annotations

import argparse
import copy
import functools
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

import numpy as np
import pandas as pd

import rllib_sipo  # noqa: F401
from rllib_sipo.algorithm.settings import SIPO_SETTING_NAMES, SIPOSettingsError, check_settings
from rllib_sipo.baselines.methods import expand_method
from rllib_sipo.envs import Navigation2D
from rllib_sipo.evaluation.archive_landmarks import archive_landmark_counts
from rllib_sipo.population import manifest as M
from rllib_sipo.population.driver import train_population
from rllib_sipo.population.experiment import deep_merge, load_experiment_file
from rllib_sipo.population.hash_seed import restart_with_fixed_hash_seed, with_fixed_hash_seed
from rllib_sipo.population.progress import markdown_table

if __package__ in (None, ""):  # run as a script: make the repository's `benchmarks` package importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import results_record
from benchmarks.results_record import add_record_argument, record_run, refuse_unknown_record  # noqa: E402 (after the path fix)

EXAMPLES = Path(__file__).resolve().parents[1] / "tuned_examples"
EVALUATION_EPISODES = 10


@dataclass(frozen=True)
class Source:
    """Where a method's config comes from on one task: a tuned example plus config values over it."""

    example: str
    overlay: Dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Method:
    label: str
    reference: str
    sources: Dict[str, Source]  # per task; a task without a source is pending for this method
    pending_reason: str = ""  # set: not runnable through this driver yet, whatever exists


@dataclass(frozen=True)
class Task:
    label: str
    scorer: str  # "archive_landmarks" or "evaluation"


TASKS = {
    "navigation": Task("Navigation2D, N_L = 4", "archive_landmarks"),
    "cooperative": Task("CooperativeLandmarks, 2 agents, 3 landmarks", "evaluation"),
}

NAV_RBF, NAV_WD, COOP_WD = "navigation_4_rbf.yaml", "navigation_4_wd.yaml", "cooperative_landmarks_wd.yaml"
NAV_RSPO = "navigation_4_rspo.yaml"


@functools.lru_cache(maxsize=None)
def load_example(name: str):
    """A tuned example, parsed once per process (callers copy its config before changing it)."""
    return load_experiment_file(str(EXAMPLES / name))


#: What makes a SIPO example RSPO: these settings, with navigation_4_rspo.yaml's values (its header says
#: where each comes from), so the cooperative variant follows the example.
RSPO_KEY_NAMES = (
    "diversity_measure",
    "action_novelty_form",
    "constraint_mode",
    "filter_intrinsic",
    "intrinsic_reward_at",
    "diversity_aggregate",
    "alpha",
    "multiplier_init",
    "multiplier_max",
)
RSPO_KEYS = {name: load_example(NAV_RSPO).config[name] for name in RSPO_KEY_NAMES}
RSPO_COOPERATIVE_DELTA = 1.65  # 1.3 x D_1 = 1.27, policy 2's first iteration, 8000-step run of seed 0


#: The methods, by command-line name. Overlays on the cooperative task map each navigation variant onto the
#: cooperative SIPO-WD example (its ``delta``/``alpha`` are on auto, see its header); nothing was tuned per method.
METHODS: Dict[str, Method] = {
    "sipo-rbf": Method(
        "SIPO-RBF",
        "Sec. 5.2, Eq. 7",
        {
            "navigation": Source(NAV_RBF),
            # The log-form RBF novelty on the same final global state; delta and alpha chosen by the driver
            # after policy 1 (App. B.6, rllib_sipo.population.calibration), as for the example's SIPO-WD.
            "cooperative": Source(COOP_WD, {"diversity_measure": "rbf", "rbf_reward_form": "log"}),
        },
    ),
    "sipo-wd": Method("SIPO-WD", "Sec. 5.2, Eq. 8", {"navigation": Source(NAV_WD), "cooperative": Source(COOP_WD)}),
    "fix-l": Method(
        "fix-L",
        "Sec. 6.3, Table 5; App. D.4 (lambda = 0.2)",
        {
            "navigation": Source("navigation_4_fixl.yaml"),
            "cooperative": Source(COOP_WD, {"hold_multipliers": True, "multiplier_init": 0.2}),
        },
    ),
    "filter": Method(
        "filter",
        "Sec. 6.3, Table 5; App. D.4 (WD setting)",
        {
            "navigation": Source("navigation_4_filter.yaml"),
            # The WD setting's multiplier bound (multiplier_init = multiplier_max 10) as the held weight, as on navigation.
            "cooperative": Source(COOP_WD, {"constraint_mode": "filter", "filter_intrinsic": "every"}),
        },
    ),
    "dipg": Method(
        "DIPG",
        "Masood & Doshi-Velez 2019; App. D.3 (MMD coefficient 0.1)",
        {
            "navigation": Source("navigation_4_dipg.yaml"),
            # SIPO-RBF's kernel (rbf_variance_per_dim x feature dim on min-max features) on the same global state.
            "cooperative": Source(COOP_WD, {"diversity_measure": "mmd", "alpha": 0.1, "delta": None}),
        },
    ),
    "ppo": Method(
        "repeated PPO (alpha = 0)",
        "no diversity: the same driver and settings",
        {"navigation": Source(NAV_RBF, {"alpha": 0.0}), "cooperative": Source(COOP_WD, {"alpha": 0.0})},
    ),
    "ce": Method(
        "CE",
        "Sec. 6.3, Table 5; App. D.4 (threshold 3.8, intrinsic scale 1/1000 of WD's)",
        {
            "navigation": Source("navigation_4_ce.yaml"),
            # As on navigation: App. D.4's threshold (3.8) and intrinsic scale (0.001), every step, the
            # per-step mean (CE takes no "auto": its D is not a state spread).
            "cooperative": Source(
                COOP_WD,
                {
                    "diversity_measure": "ce",
                    "intrinsic_reward_at": "every_step",
                    "diversity_aggregate": "mean",
                    "delta": 3.8,
                    "alpha": 0.001,
                },
            ),
        },
    ),
    "rspo": Method(
        "RSPO",
        "Zhou et al. 2022; App. D.3",
        {
            "navigation": Source(NAV_RSPO),
            # navigation_4_rspo.yaml's RSPO keys on the cooperative example. Its threshold is per task (not in
            # the authors' repository): App. B.6's 1.3 x D_1, as navigation's, with D_1 measured at policy 2's
            # first iteration in an 8000-step run of this source (README, "Baselines and ablations compared").
            "cooperative": Source(COOP_WD, {**RSPO_KEYS, "delta": RSPO_COOPERATIVE_DELTA}),
        },
    ),
    "dvd": Method(
        "DvD",
        "Parker-Holder et al. 2020; App. D.3 (one-hot actions, sigma^2 = embedding length, bandit arms 0 / 0.5)",
        # Navigation only: DvD trains the population jointly (pbt_members), and the cooperative example's
        # delta/alpha are on auto, which no joint run can calibrate; a cooperative DvD overlay is not written yet.
        {"navigation": Source("navigation_4_dvd.yaml")},
    ),
    "smerl": Method(
        "SMERL",
        "Kumar et al. 2020; App. D.3 (alpha 0.1, threshold 0.9 x the success return)",
        {
            # SIPO-WD's navigation settings (its header); smerl_latents is set to the population's size
            # (run_population); the driver trains the one policy for M x the per-policy steps.
            "navigation": Source("navigation_4_smerl.yaml"),
        },
    ),
    "pbt": Method(
        "PBT",
        "Eq. 1, Sec. 4.1, Tables 1 and 5",
        {
            # Table 1: PBT beside IL under one measure (SIPO-RBF's navigation settings).
            "navigation": Source("navigation_4_pbt.yaml"),
            # Table 5: the PBT ablation of SIPO-WD (the example already normalizes no features: min-max bounds
            # come from archive files, which PBT has none of); each member is one policy shared by the agents
            # of its episodes, so no shared_policy. PBT
            # takes no "auto" (no policy 1 trains first): delta 2.0 and alpha 0.05, about what the example's
            # auto chose on layouts 0 and 1 (2.23 / 2.12, 0.081 / 0.048).
            "cooperative": Source(COOP_WD, {"pbt_members": 3, "shared_policy": None, "delta": 2.0, "alpha": 0.05}),
        },
    ),
}
DEFAULT_METHODS = list(METHODS)


def pending_reason(method: str, task: str) -> Optional[str]:
    """Why ``method`` cannot run on ``task`` on this checkout (None: it can)."""
    entry = METHODS[method]
    if entry.pending_reason:
        return entry.pending_reason
    source = entry.sources.get(task)
    if source is None:
        return f"no source for task {task!r}"
    if not (EXAMPLES / source.example).is_file():
        return f"tuned_examples/{source.example} does not exist yet"
    config, _, _ = method_spec(method, task)
    config = expand_method(config)  # "method: smerl" in the example -> its settings
    sipo_values = {k: v for k, v in config.items() if k in SIPO_SETTING_NAMES}
    try:
        check_settings(sipo_values)
    except SIPOSettingsError as error:
        return f"its settings are not available here ({error})"
    return None


def method_spec(method: str, task: str) -> Tuple[Dict[str, Any], int, Dict[str, Any]]:
    """The method's config on ``task`` (example + overlay), its number of policies and its archive settings."""
    source = METHODS[method].sources[task]
    spec = load_example(source.example)
    config = deep_merge(copy.deepcopy(spec.config), source.overlay)
    return config, spec.settings.num_policies, spec.settings


def score_navigation(run_dir: str, records: List[Dict[str, Any]], layout_seed: int) -> Tuple[List[str], List[float]]:
    """Each policy's main landmark and success rate, from its archive episodes."""
    env = Navigation2D(num_landmarks=4, layout_seed=layout_seed)
    strategies, success = [], []
    for record in records:
        counts = archive_landmark_counts(os.path.join(run_dir, record[M.ARCHIVE_PATH]), env)
        reached = counts[:-1]
        strategies.append(str(int(np.argmax(reached))) if reached.sum() else "-")
        success.append(float(reached.sum() / max(1, counts.sum())))
    return strategies, success


def score_by_evaluation(run_dir: str) -> Tuple[List[str], List[float]]:
    """Each policy's most frequent outcome (landmark assignment) and success rate, from greedy episodes."""
    from rllib_sipo.evaluation.rollouts import evaluate_population, main_landmark

    evaluation = evaluate_population(run_dir, episodes=EVALUATION_EPISODES)
    # A strategy is a whole assignment: a main outcome in which some agent covers no landmark counts as none.
    strategies = [main_landmark(r) or "-" for r in evaluation.rollouts]
    strategies = ["-" if label.endswith("=-") or "=-," in label else label for label in strategies]
    success = [float(np.mean(r.terminated)) for r in evaluation.rollouts]
    return strategies, success


def run_population(
    method: str,
    task: str,
    seed: int,
    steps: int,
    out: Path,
    num_policies: Optional[int] = None,
    batch: Optional[int] = None,
) -> Dict[str, Any]:
    config, default_policies, settings = method_spec(method, task)
    config["env_config"] = {**config.get("env_config", {}), "layout_seed": seed}
    config["seed"] = 1000 * seed
    if batch:  # smoke runs only: the comparison itself uses the YAMLs' batches
        config.update(train_batch_size_per_learner=batch, minibatch_size=max(1, batch // 2), num_epochs=1)
    policies = num_policies or default_policies
    if config.get("pbt_members"):  # PBT trains all the population's policies as members of one run
        config["pbt_members"] = policies
    if config.get("smerl_latents"):  # SMERL: one latent per policy of the population
        config["smerl_latents"] = policies
    run_dir = out / task / method / f"seed{seed}"
    finished_before = results_record.finished_policies(run_dir)
    start = time.time()
    # Every method runs the paper's Algorithm 1: the SIPO-WD examples' restart_infeasible is not passed on
    # (restarts apply only to the Lagrangian methods and would favour them; benchmarks/landmarks.py compares them).
    result = train_population(
        config,
        policies,
        str(run_dir),
        {"num_env_steps_sampled_lifetime": steps},
        archive_episodes=settings.archive_episodes,
        archive_explore=settings.archive_explore,
        progress_output=False,
    )
    records = result.manifest[M.POLICIES]
    if TASKS[task].scorer == "archive_landmarks":
        strategies, success = score_navigation(str(run_dir), records, seed)
    else:
        strategies, success = score_by_evaluation(str(run_dir))
    return {
        "task": task,
        "method": METHODS[method].label,
        "seed": seed,
        "policies": policies,
        "distinct": len({s for s in strategies if s != "-"}),
        "strategies": " ".join(s.replace(" ", "") for s in strategies),
        "success_rate": float(np.mean(success)),
        "env_steps_per_policy": int(np.mean([r.get(M.ENV_STEPS) or 0 for r in records])),
        "population_wall_s": round(sum(r.get(M.WALL_TIME_S) or 0.0 for r in records), 1),
        "this_call_s": round(time.time() - start, 1),
        "policies_trained_here": results_record.finished_policies(run_dir) - finished_before,
    }


def finished_policies(method: str, task: str, seed: int, out: Path) -> int:
    """How many policies of the population's run directory are finished (0 if it does not exist yet)."""
    return results_record.finished_policies(out / task / method / f"seed{seed}")


def summarize(rows: List[Dict[str, Any]]) -> pd.DataFrame:
    frame = pd.DataFrame(rows)
    summary = (
        frame.groupby(["task", "method"], sort=False)
        .agg(
            seeds=("seed", "count"),
            policies=("policies", "first"),
            mean=("distinct", "mean"),
            std=("distinct", lambda s: s.std(ddof=0)),
            per_seed=("distinct", lambda s: " ".join(map(str, s))),
            success=("success_rate", "mean"),
            env_steps_per_policy=("env_steps_per_policy", "mean"),
            wall_s_per_population=("population_wall_s", "mean"),
        )
        .reset_index()
    )
    summary["distinct strategies"] = [
        f"{m:.2f} ({s:.2f}) of {p}" for m, s, p in zip(summary["mean"], summary["std"], summary["policies"])
    ]
    summary["success rate"] = summary["success"].map(lambda v: f"{v:.2f}")
    summary["env_steps_per_policy"] = summary["env_steps_per_policy"].round().astype(int)
    summary["wall_s_per_population"] = summary["wall_s_per_population"].round(1)
    return summary


COLUMNS = [
    "task",
    "method",
    "seeds",
    "distinct strategies",
    "per_seed",
    "success rate",
    "env_steps_per_policy",
    "wall_s_per_population",
]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--methods", nargs="+", default=DEFAULT_METHODS, choices=sorted(METHODS))
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=sorted(TASKS))
    parser.add_argument("--seeds", type=int, nargs="+", default=list(range(6)), help="seeds (Table 1: 6)")
    parser.add_argument(
        "--steps",
        type=int,
        default=None,
        help="env steps per policy, for every method (default: the task's SIPO-WD YAML)",
    )
    parser.add_argument("--policies", type=int, default=None, help="policies per population (default: the YAML's)")
    parser.add_argument(
        "--batch", type=int, default=None, help="smoke runs: train batch per iteration, one epoch (default: the YAML's)"
    )
    parser.add_argument("--out", type=Path, default=Path("runs/compare"))
    parser.add_argument(
        "--finished-only",
        action="store_true",
        help="score the populations that are finished and train nothing (the others are listed as not finished)",
    )
    add_record_argument(parser, "compare_navigation")
    args = parser.parse_args(argv)
    started = time.time()
    refuse_unknown_record(parser, args.record)

    import ray

    if not ray.is_initialized():  # a caller's own session (tests) is kept
        ray.init(
            address="local",
            num_cpus=os.cpu_count(),
            include_dashboard=False,
            log_to_driver=False,
            configure_logging=False,
            runtime_env=with_fixed_hash_seed(),  # the cooperative rows repeat when rerun
        )
    rows, pending, unfinished = [], [], []
    for task in args.tasks:
        # One budget per policy for every method on a task: the SIPO-WD example's unless --steps says otherwise.
        steps = (
            args.steps or load_example(METHODS["sipo-wd"].sources[task].example).stop["num_env_steps_sampled_lifetime"]
        )
        for method in args.methods:
            reason = pending_reason(method, task)
            if reason:
                pending.append((task, METHODS[method].label, reason))
                print(f"{task} {METHODS[method].label}: pending ({reason})", flush=True)
                continue
            for seed in args.seeds:
                if args.finished_only:
                    policies = args.policies or method_spec(method, task)[1]
                    done = finished_policies(method, task, seed, args.out)
                    if done < policies:
                        unfinished.append((task, METHODS[method].label, seed, f"{done} of {policies}"))
                        continue
                row = run_population(method, task, seed, steps, args.out, args.policies, args.batch)
                rows.append(row)
                print(
                    f"{task} {row['method']:<24} seed {seed}: {row['distinct']} distinct ({row['strategies']}), "
                    f"success {row['success_rate']:.2f}, {row['population_wall_s']} s",
                    flush=True,
                )
    args.out.mkdir(parents=True, exist_ok=True)
    parts = []
    if rows:
        pd.DataFrame(rows).to_csv(args.out / "compare_per_seed.csv", index=False)
        summarize(rows).to_csv(args.out / "compare.csv", index=False)
        parts.append(render_tables(rows).rstrip())
    if pending:
        parts += ["Pending (not run):", markdown_table(["task", "method", "why"], [list(p) for p in pending])]
    if unfinished:
        parts += [
            "Not finished (--finished-only: not scored):",
            markdown_table(["task", "method", "seed", "policies finished"], [list(u) for u in unfinished]),
        ]
    text = "\n\n".join(parts) + "\n"
    (args.out / "compare.md").write_text(text)
    print(text)
    if args.record and rows:
        print(f"recorded in {record_run(args.record, rows, 'benchmarks/compare.py', argv, started)}")


def render_tables(rows: List[Dict[str, Any]]) -> str:
    """The benchmark's Markdown: per task and method the distinct strategies over seeds, then every seed."""
    per_seed = pd.DataFrame(rows)
    summary = summarize(rows)
    return (
        markdown_table(COLUMNS, summary[COLUMNS].astype(str).values.tolist())
        + "\n\nPer seed:\n\n"
        + markdown_table(list(per_seed.columns), per_seed.astype(str).values.tolist())
        + "\n"
    )


if __name__ == "__main__":
    restart_with_fixed_hash_seed()  # archives are collected in this process: the same agent order every run
    main()
