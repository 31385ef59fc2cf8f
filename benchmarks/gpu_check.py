"""The navigation population with its learner on a GPU, beside the same population on the CPU.

A check to run where a machine with a CUDA device is at hand (a few minutes; nothing in the package
needs a GPU). It trains the tuned SIPO-RBF navigation population (``tuned_examples/navigation_4_rbf.yaml``,
the rows of ``benchmarks/landmarks.py``) twice on one landmark layout: once as the example ships (the
learner on the CPU) and once with ``num_gpus_per_learner: 1``, where the learner, and with it the
intrinsic reward against the archives (:mod:`rllib_sipo.algorithm.archive_states` keeps the archived
states on the learner's device), runs on CUDA. Then it builds policy 2 of the GPU population from its
manifest and reports the device of the learner and of the archived states it scores against, so the
table says where the reward was computed, not only where it was asked to be.

    python benchmarks/gpu_check.py                         # CPU and CUDA, N_L = 4, seed 0, 80k steps per policy
    python benchmarks/gpu_check.py --steps 160000          # the landmarks table's budget
    python benchmarks/gpu_check.py --devices cpu           # the CPU half alone (any machine)

Prints one row per device in the landmarks table's format (policy -> landmark, distinct landmarks,
wall time) and writes ``gpu_check.md`` into ``--out``. A GPU run is not bit-identical to a CPU run
(CUDA's kernels sum in another order), so the landmarks may differ where a policy's choice is close;
what must hold is that the CUDA population trains, meets its constraints and finds landmarks as the CPU
one does. Exits 2 with the reason when ``cuda`` is asked for and no CUDA device is visible.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Dict, List

import torch

if __package__ in (None, ""):  # run as a script: make the repository's `benchmarks` package importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks.landmarks import run_population  # noqa: E402 (after the path fix above)
from rllib_sipo.population import manifest as M  # noqa: E402
from rllib_sipo.population.progress import markdown_table  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
DEVICES = ("cpu", "cuda")
#: The config added for the CUDA run: one GPU for the (local) learner, RLlib's own setting.
GPU_LEARNER = {"num_gpus_per_learner": 1}


def learner_devices(run_dir: Path) -> Dict[str, str]:
    """Where policy 2 of the population in ``run_dir`` computes: its learner's device and that of the
    archived states its intrinsic reward scores against (built from the manifest, not trained)."""
    from rllib_sipo.evaluation.rollouts import checkpoint_config

    manifest = M.Manifest.load(str(run_dir))
    records = [r for r in manifest.policies if r.get(M.CHECKPOINT_PATH)]
    if len(records) < 2:
        return {"learner": "n/a", "archives": "n/a"}
    record = records[1]
    archives = [os.path.join(str(run_dir), a) for a in record.get(M.ARCHIVES_USED) or []]
    config = checkpoint_config(os.path.join(str(run_dir), record[M.CHECKPOINT_PATH]), archives, run_dir=str(run_dir))
    algo = config.build_algo()
    try:
        answers = algo.learner_group.foreach_learner(
            lambda learner: (str(learner.device), sorted({str(s.device) for s in learner._sipo_archives.states}))
        )
        learner, archive_devices = [a.get() for a in answers][0]
    finally:
        algo.stop()
    return {"learner": learner, "archives": " ".join(archive_devices)}


def provenance(argv: List[str]) -> str:
    """The command, commit, machine and GPU of this run, for the results page."""
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True)
    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no CUDA device"
    return (
        f"`python benchmarks/gpu_check.py {' '.join(argv)}` at commit `{commit.stdout.strip() or 'unknown'}`, "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, on {platform.node()} ({os.cpu_count()} CPUs, {gpu}), "
        f"torch {torch.__version__}."
    )


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--devices", nargs="+", default=list(DEVICES), choices=DEVICES)
    parser.add_argument("--landmarks", type=int, default=4, choices=[4, 5])
    parser.add_argument("--seed", type=int, default=0, help="layout and base seed, as in benchmarks/landmarks.py")
    parser.add_argument("--steps", type=int, default=80_000, help="env steps per policy")
    parser.add_argument("--out", type=Path, default=Path("runs/gpu_check"))
    args = parser.parse_args(argv)
    if "cuda" in args.devices and not torch.cuda.is_available():
        print(
            "gpu_check: --devices includes cuda, but torch sees no CUDA device "
            f"(torch {torch.__version__}, CUDA build: {torch.version.cuda}). Run it on a machine with a GPU and a "
            "CUDA build of torch, or pass --devices cpu.",
            file=sys.stderr,
        )
        return 2

    import ray

    ray.init(address="local", include_dashboard=False, log_to_driver=False, configure_logging=False)
    rows = []
    for device in args.devices:
        extra = GPU_LEARNER if device == "cuda" else {}
        row = run_population("rbf", args.landmarks, args.seed, args.steps, args.out / device, extra_config=extra)
        run_dir = args.out / device / f"nl{args.landmarks}" / "rbf" / f"seed{args.seed}"
        where = learner_devices(run_dir)
        rows.append(
            [
                device,
                str(args.landmarks),
                str(args.seed),
                f"{row['distinct_landmarks']} of {args.landmarks}",
                row["policy_landmarks"],
                str(row["env_steps_per_policy"]),
                where["learner"],
                where["archives"],
                str(row["population_wall_s"]),
            ]
        )
        print(f"{device}: {rows[-1]}", flush=True)
    columns = [
        "run",
        "N_L",
        "seed",
        "distinct landmarks",
        "policy -> landmark",
        "env steps per policy",
        "learner device (policy 2)",
        "archived states on",
        "wall s",
    ]
    text = provenance(argv) + "\n\n" + markdown_table(columns, rows) + "\n"
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "gpu_check.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
