"""Env steps per second of our navigation training and of a whole population (issue "Performance").

Two measurements, both on Navigation2D with 4 landmarks and PPO's 4000-step batches:

1. ``settings``: one PPO training iteration (sampling + 10 epochs of updates) under the RLlib
   settings that matter on this small env: vectorized envs per env runner and the model width. The
   variants run alternately, one iteration each per round, and the table reports medians, so machine
   load hits every variant alike. The tuned navigation examples use the last row's settings.
2. ``population``: the end-to-end wall time of the tuned SIPO-RBF population
   (``tuned_examples/navigation_4_rbf.yaml``, 4 policies) at the authors' budget of 320k env steps per
   policy, with everything the driver does (Tune trial start, checkpoints, archive rollouts), its
   env steps/s, and the landmarks it found. Reference: the issue's figure for the authors' single-file
   script, the same 4 x 320k population in about 8.5 minutes on one core (~2,500 env steps/s); part 3
   measures theirs beside ours instead (341 s there, on the quiet machine).

    OMP_NUM_THREADS=1 python benchmarks/throughput.py                 # both parts
    OMP_NUM_THREADS=1 python benchmarks/throughput.py --part settings --rounds 5
    OMP_NUM_THREADS=1 python benchmarks/throughput.py --part population --steps 320000
    OMP_NUM_THREADS=1 python benchmarks/throughput.py --part episodes --rounds 5   # short episodes (issue 14)
    OMP_NUM_THREADS=1 python benchmarks/throughput.py --part multi-agent --rounds 5   # RLlib's vs our runner
    OMP_NUM_THREADS=1 python benchmarks/throughput.py --part multi-agent-training --iterations 25
    OMP_NUM_THREADS=1 python benchmarks/throughput.py --part versus-authors --authors-repo /path/to/sipo

3. ``versus-authors``: part 2 and the authors' own script (``scripts/pbt_vs_iter.py --paradigm iter``
   from a checkout of their repository, run as :mod:`benchmarks.authors_navigation` describes) at
   the same time, each pinned to its own core (``taskset``), both at the authors' 4 x 320k budget;
   prints both whole-process wall times, their ratio and the landmarks each population reached (each
   on its own layout: the two scripts draw landmarks differently).

``OMP_NUM_THREADS=1`` pins torch to one thread per process: for these tiny networks, threads only add
synchronization, and the authors' figure is for one core too.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
from ray.rllib.algorithms.ppo import PPOConfig

import rllib_sipo  # noqa: F401  (registers the environments)
from rllib_sipo.population.progress import markdown_table

AUTHORS_POPULATION_S = 8.5 * 60  # issue "Performance": authors' script, 4 x 320k env steps, one core
BATCH = 4000

#: (label, envs per env runner, hidden layers); the last row is what the tuned examples use.
SETTINGS = [
    ("RLlib defaults: 1 env, [256, 256]", 1, [256, 256]),
    ("16 envs, [256, 256] (before)", 16, [256, 256]),
    ("32 envs, [256, 256]", 32, [256, 256]),
    ("32 envs, [64, 64] (tuned examples)", 32, [64, 64]),
]


def settings_config(num_envs: int, hidden) -> PPOConfig:
    """Navigation PPO as in the tuned examples (Table 10), varying only the speed settings."""
    return (
        PPOConfig()
        .environment("Navigation2D", env_config={"num_landmarks": 4})
        .env_runners(num_env_runners=0, num_envs_per_env_runner=num_envs)
        .training(train_batch_size_per_learner=BATCH, minibatch_size=500, num_epochs=10, gamma=0.997, lr=3e-4)
        .rl_module(model_config={"fcnet_hiddens": list(hidden)})
        .debugging(seed=0)
    )


def measure_settings(rounds: int) -> pd.DataFrame:
    algos = {label: settings_config(envs, hidden).build_algo() for label, envs, hidden in SETTINGS}
    times = {label: [] for label in algos}
    try:
        for algo in algos.values():
            algo.train()  # warm-up
        for _ in range(rounds):
            for label, algo in algos.items():
                start = time.perf_counter()
                result = algo.train()
                times[label].append(time.perf_counter() - start)
                steps = result["env_runners"]["num_env_steps_sampled"]
                assert steps >= BATCH, f"{label}: sampled {steps} < {BATCH} env steps in one iteration"
    finally:
        for algo in algos.values():
            algo.stop()
    baseline = statistics.median(times[SETTINGS[0][0]])
    return pd.DataFrame(
        [
            {
                "settings": label,
                "median_s_per_iter": round(statistics.median(t), 3),
                "min_s": round(min(t), 3),
                "env_steps_per_s": round(BATCH / statistics.median(t)),
                "speedup_vs_defaults": round(baseline / statistics.median(t), 2),
            }
            for label, t in times.items()
        ]
    )


EPISODE_LENGTHS = (6, 12, 25, 50, 100)


#: (normalize_actions, gym_env_vectorize_mode) variants of --part episodes; the last is the tuned examples'.
EPISODE_VARIANTS = ((True, "sync"), (False, "sync"), (False, "vector_entry_point"))


def time_batches(runners: dict, rounds: int):
    """Samples one ``BATCH``-step batch from every env runner per round, alternating, after one warm-up batch
    each; returns per runner key the sampling times and the finished episodes per batch, and stops the runners."""
    times = {key: [] for key in runners}
    episodes = {key: [] for key in runners}
    try:
        for runner in runners.values():
            runner.sample(num_timesteps=BATCH)  # warm-up
        for _ in range(rounds):
            for key, runner in runners.items():
                start = time.perf_counter()
                sampled = runner.sample(num_timesteps=BATCH)
                times[key].append(time.perf_counter() - start)
                episodes[key].append(sum(e.is_done for e in sampled))
    finally:
        for runner in runners.values():
            runner.stop()
    return times, episodes


def measure_episodes(rounds: int, lengths=EPISODE_LENGTHS) -> pd.DataFrame:
    """Sampling time of one 4000-step batch (env runner only, no learning) as episodes get short.

    An untrained [64, 64] policy with 32 envs; ``max_episode_steps = L`` ends (almost) every episode by
    truncation after ``L`` steps, so a batch holds ~4000 / L episodes: the trained navigation policies
    reach a landmark in ~6 steps. Variants (:data:`EPISODE_VARIANTS`): RLlib's ``normalize_actions`` on
    and off, and RLlib's synchronous vectorization (``SyncVectorEnv`` of 32 ``Navigation2D``) against
    ``Navigation2DVector`` (``gym_env_vectorize_mode: vector_entry_point``). A least-squares line
    ``t = a + b * episodes`` over the lengths splits each variant's time into per-step and per-episode work.
    """
    from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner

    runners = {}
    for normalize, mode in EPISODE_VARIANTS:
        for length in lengths:
            config = (
                settings_config(32, [64, 64])
                .environment(env_config={"num_landmarks": 4, "max_episode_steps": length}, normalize_actions=normalize)
                .env_runners(num_env_runners=0, gym_env_vectorize_mode=mode)
            )
            runners[normalize, mode, length] = SingleAgentEnvRunner(config=config, worker_index=0, num_workers=0)
    times, episodes = time_batches(runners, rounds)
    rows = []
    for normalize, mode in EPISODE_VARIANTS:
        keys = [(normalize, mode, length) for length in lengths]
        medians = [statistics.median(times[k]) for k in keys]
        done = [statistics.median(episodes[k]) for k in keys]
        slope, intercept = np.polyfit(done, medians, 1)
        for key, median, count in zip(keys, medians, done):
            rows.append(
                {
                    "normalize_actions": normalize,
                    "gym_env_vectorize_mode": mode,
                    "max_episode_steps": key[2],
                    "episodes_per_batch": int(count),
                    "sample_s_per_4000_steps": round(median, 3),
                    "env_steps_per_s": round(BATCH / median),
                    "fit_ms_per_episode": round(1e3 * slope, 3),
                    "fit_s_per_batch_without_episodes": round(intercept, 3),
                }
            )
    return pd.DataFrame(rows)


MULTI_AGENT_EPISODE_LENGTHS = (5, 25, 100)


def measure_multi_agent(rounds: int, lengths=MULTI_AGENT_EPISODE_LENGTHS) -> pd.DataFrame:
    """Sampling time of one 4000-step batch of the cooperative example, RLlib's multi-agent runner vs ours.

    ``tuned_examples/cooperative_landmarks_wd.yaml`` (2 agents, one shared policy, 4 envs), untrained
    policy, ``max_episode_steps = L`` so a batch holds ~4000 / L episodes (trained policies there reach
    their landmarks in ~5 steps). RLlib 2.61's ``MultiAgentEnvRunner`` against
    :class:`rllib_sipo.algorithm.env_runner.SIPOMultiAgentEnvRunner` (what SIPO configs sample
    multi-agent envs with), alternating, one batch each per round, medians.
    """
    from ray.rllib.env.multi_agent_env_runner import MultiAgentEnvRunner

    from rllib_sipo.algorithm.env_runner import SIPOMultiAgentEnvRunner
    from rllib_sipo.population.experiment import build_sipo_config, load_experiment_file

    example = load_experiment_file(
        str(Path(__file__).resolve().parents[1] / "tuned_examples/cooperative_landmarks_wd.yaml")
    )
    classes = {"RLlib MultiAgentEnvRunner": MultiAgentEnvRunner, "SIPOMultiAgentEnvRunner": SIPOMultiAgentEnvRunner}
    runners = {}
    for length in lengths:
        env_config = {**example.config["env_config"], "max_episode_steps": length}
        for name, cls in classes.items():
            config = build_sipo_config(example.config).environment(env_config=env_config)
            config.validate()
            runners[name, length] = cls(config=config, worker_index=0, num_workers=0)
    times, episodes = time_batches(runners, rounds)
    rows = []
    for length in lengths:
        theirs, ours = (statistics.median(times[name, length]) for name in classes)
        rows.append(
            {
                "max_episode_steps": length,
                "episodes_per_batch": int(statistics.median(episodes["SIPOMultiAgentEnvRunner", length])),
                "rllib_s_per_4000_steps": round(theirs, 3),
                "ours_s_per_4000_steps": round(ours, 3),
                "ours_env_steps_per_s": round(BATCH / ours),
                "speed-up": round(theirs / ours, 2),
            }
        )
    return pd.DataFrame(rows)


def measure_multi_agent_training(iterations: int) -> pd.DataFrame:
    """Wall time of the cooperative example's first policy (no archives), RLlib's runner vs ours, one after the other.

    ``iterations`` PPO iterations of 4000 env steps (25 = the example's 100k budget) with each runner
    class, same seed; also reports whether both runs logged the same episode return in every iteration
    (they should: the runners return the same episodes).
    """
    from ray.rllib.env.multi_agent_env_runner import MultiAgentEnvRunner

    from rllib_sipo.algorithm.env_runner import SIPOMultiAgentEnvRunner
    from rllib_sipo.population.experiment import build_sipo_config, load_experiment_file

    example = load_experiment_file(
        str(Path(__file__).resolve().parents[1] / "tuned_examples/cooperative_landmarks_wd.yaml")
    )
    runs = {}
    for name, cls in (
        ("RLlib MultiAgentEnvRunner", MultiAgentEnvRunner),
        ("SIPOMultiAgentEnvRunner", SIPOMultiAgentEnvRunner),
    ):
        algo = build_sipo_config(example.config).env_runners(env_runner_cls=cls).build_algo()
        try:
            start = time.perf_counter()
            returns = [algo.train()["env_runners"]["episode_return_mean"] for _ in range(iterations)]
            runs[name] = (time.perf_counter() - start, returns)
        finally:
            algo.stop()
    (theirs, their_returns), (ours, our_returns) = runs.values()
    return pd.DataFrame(
        [
            {
                "iterations": iterations,
                "rllib_wall_s": round(theirs, 1),
                "ours_wall_s": round(ours, 1),
                "ours_env_steps_per_s": round(iterations * BATCH / ours),
                "speed-up": round(theirs / ours, 2),
                "final_return": round(our_returns[-1], 3),
                "same_returns_every_iteration": our_returns == their_returns,
            }
        ]
    )


def measure_population(steps: int, seed: int, out: Path) -> pd.DataFrame:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script: make `benchmarks` importable
    from benchmarks.landmarks import run_population

    row = run_population("rbf", 4, seed, steps, out)
    total_steps = row["env_steps_per_policy"] * len(row["policy_landmarks"].split())
    return pd.DataFrame(
        [
            {
                "population": f"SIPO-RBF, 4 landmarks, seed {seed}",
                "policies": len(row["policy_landmarks"].split()),
                "env_steps_per_policy": row["env_steps_per_policy"],
                # Sum of the manifest's per-policy wall times (trial start to archive written), so a
                # resumed run dir reports the time its policies took, not this call's.
                "wall_s": row["population_wall_s"],
                "env_steps_per_s": round(total_steps / row["population_wall_s"]),
                "authors_wall_s": AUTHORS_POPULATION_S,
                "ratio_to_authors": round(row["population_wall_s"] / AUTHORS_POPULATION_S, 2),
                "distinct_landmarks": row["distinct_landmarks"],
            }
        ]
    )


def measure_versus_authors(repo: Path, seed: int, out: Path) -> pd.DataFrame:
    """Both populations at once, ours on core 0 and the authors' on core 1 (whole processes timed)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import subprocess

    from benchmarks.authors_navigation import (
        AUTHORS_POLICIES,
        AUTHORS_STEPS_PER_POLICY,
        LOG_FILE,
        authors_landmarks,
        start_authors,
    )

    out.mkdir(parents=True, exist_ok=True)
    cores = sorted(os.sched_getaffinity(0))
    ours_core, theirs_core = (cores[0], cores[1]) if len(cores) >= 2 else (None, None)
    ours_command = [sys.executable, __file__, "--part", "population", "--steps", str(AUTHORS_STEPS_PER_POLICY)]
    ours_command += ["--seed", str(seed), "--out", str(out / "ours"), "--csv", str(out / "ours.csv")]
    if ours_core is not None:
        ours_command = ["taskset", "-c", str(ours_core), *ours_command]
    started = time.perf_counter()
    with open(out / "ours_output.txt", "w") as output:
        ours = subprocess.Popen(ours_command, stdout=output, stderr=subprocess.STDOUT)
    theirs = start_authors(sys.executable, repo, seed, out / "authors", theirs_core)
    ended = {}
    while len(ended) < 2:
        for name, process in (("ours", ours), ("authors", theirs)):
            if name not in ended and process.poll() is not None:
                ended[name] = time.perf_counter() - started
                if process.returncode != 0:
                    raise RuntimeError(f"{name} exited with {process.returncode}: see {out}/*output.txt")
        time.sleep(0.5)
    ours_row = pd.read_csv(out / "ours.csv").iloc[0]
    their_landmarks = authors_landmarks((out / "authors" / LOG_FILE).read_text())
    rows = [
        {
            "population": f"ours: tuned_examples/navigation_4_rbf.yaml, seed {seed}",
            "core": ours_core,
            "policies": int(ours_row["policies"]),
            "env_steps_per_policy": int(ours_row["env_steps_per_policy"]),
            "whole_process_s": round(ended["ours"], 1),
            "distinct_landmarks": int(ours_row["distinct_landmarks"]),
        },
        {
            "population": f"authors: scripts/pbt_vs_iter.py --paradigm iter --seed {seed}",
            "core": theirs_core,
            "policies": AUTHORS_POLICIES,
            "env_steps_per_policy": AUTHORS_STEPS_PER_POLICY,
            "whole_process_s": round(ended["authors"], 1),
            "distinct_landmarks": len({lm for lm in their_landmarks if lm is not None}),
        },
    ]
    table = pd.DataFrame(rows)
    table["ratio_to_authors"] = (table["whole_process_s"] / ended["authors"]).round(2)
    return table


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--part",
        choices=["settings", "population", "episodes", "multi-agent", "multi-agent-training", "both", "versus-authors"],
        default="both",
        help="both = settings and population; episodes = sampling time as episodes get short (issue 14)",
    )
    parser.add_argument("--rounds", type=int, default=5, help="timed iterations per settings variant")
    parser.add_argument(
        "--iterations", type=int, default=25, help="--part multi-agent-training: PPO iterations per run"
    )
    parser.add_argument("--steps", type=int, default=320_000, help="env steps per policy for --part population")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None, help="run dir for the population (default: a temp dir)")
    parser.add_argument("--markdown", type=Path)
    parser.add_argument("--csv", type=Path, help="also write the last table as CSV")
    parser.add_argument(
        "--authors-repo", type=Path, help="--part versus-authors: a checkout of github.com/garrett4wade/sipo"
    )
    args = parser.parse_args(argv)
    if args.part == "versus-authors":
        if args.authors_repo is None:
            parser.error("--part versus-authors needs --authors-repo (a checkout of github.com/garrett4wade/sipo)")
        with tempfile.TemporaryDirectory() as tmp:
            table = measure_versus_authors(args.authors_repo, args.seed, args.out or Path(tmp))
        text = (
            "Ours and the authors' navigation population side by side, one core each, "
            f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}\n\n"
            + markdown_table(list(table.columns), table.astype(str).values.tolist())
        )
        print(text, flush=True)
        if args.markdown:
            args.markdown.write_text(text + "\n")
        return

    import ray

    ray.init(num_cpus=os.cpu_count(), include_dashboard=False, log_to_driver=False, configure_logging=False)
    sections = []
    threads = os.environ.get("OMP_NUM_THREADS", "unset")

    def report(title: str, table: pd.DataFrame) -> pd.DataFrame:
        sections.append(f"{title}\n\n" + markdown_table(list(table.columns), table.astype(str).values.tolist()))
        print(sections[-1], flush=True)
        return table

    if args.part in ("settings", "both"):
        table = report(
            f"PPO iteration on Navigation2D (4 landmarks), batch {BATCH}, minibatch 500, 10 epochs, "
            f"{args.rounds} alternating rounds (medians), OMP_NUM_THREADS={threads}",
            measure_settings(args.rounds),
        )
    if args.part == "episodes":
        table = report(
            f"Env-runner sampling of {BATCH} steps (no learning), Navigation2D (4 landmarks), 32 envs, [64, 64], "
            f"untrained policy, episodes truncated at max_episode_steps, {args.rounds} alternating rounds (medians), "
            f"OMP_NUM_THREADS={threads}",
            measure_episodes(args.rounds),
        )
    if args.part == "multi-agent":
        table = report(
            f"Env-runner sampling of {BATCH} steps (no learning), CooperativeLandmarks (cooperative_landmarks_wd.yaml, "
            f"4 envs), untrained policy, episodes truncated at max_episode_steps, {args.rounds} alternating rounds "
            f"(medians), OMP_NUM_THREADS={threads}",
            measure_multi_agent(args.rounds),
        )
    if args.part == "multi-agent-training":
        table = report(
            f"First policy of cooperative_landmarks_wd.yaml, {args.iterations} iterations x {BATCH} env steps, each env "
            f"runner class in turn, OMP_NUM_THREADS={threads}",
            measure_multi_agent_training(args.iterations),
        )
    if args.part in ("population", "both"):
        with tempfile.TemporaryDirectory() as tmp:
            table = report(
                f"End-to-end population (driver, Tune, checkpoints, archives included), OMP_NUM_THREADS={threads}",
                measure_population(args.steps, args.seed, args.out or Path(tmp)),
            )
    if args.markdown:
        args.markdown.write_text("\n\n".join(sections) + "\n")
    if args.csv:
        table.to_csv(args.csv, index=False)


if __name__ == "__main__":
    main()
