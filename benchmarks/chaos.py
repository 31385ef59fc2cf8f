"""Chaos: stop a tiny population's driver at random moments and check that the rerun finishes it intact.

Each trial trains a fresh 2-policy Navigation2D population with ``rllib-sipo train`` (a real
process, Ray and Tune included), sends it SIGKILL (to its whole process group, like a crash or an
OOM kill), SIGINT (to its process group, as Ctrl-C in a terminal does) or SIGTERM (to its process
group, as ``timeout``, ``kill -TERM -PGID``, systemd and batch schedulers do) at a moment drawn
uniformly over an uninterrupted run's duration, then reruns the same command until it exits 0. It checks:

* the killed run's exit status (SIGINT: 130 and SIGTERM: 143, with "rerun ... to resume"; SIGKILL: -9);
* the rerun finishes every policy (exit 0, every manifest record ``finished``);
* no finished policy was retrained: every record that was ``finished`` when the signal came is
  unchanged after the rerun, and so is its archive file (same bytes);
* every archive verifies whole (``read_archive``) and has the checksum its record holds.

It prints one row per trial (signal, moment, what the driver was doing then, exit statuses, what
the rerun did) and a summary line, and exits 1 if any trial failed::

    python benchmarks/chaos.py                    # 20 trials (about 25 minutes on 2 cores)
    python benchmarks/chaos.py --trials 3 --seed 2 --signals KILL,INT
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from typing import Any, Dict, List, Optional

import yaml

from rllib_sipo.archives.format import ArchiveError, read_archive
from rllib_sipo.population import manifest as M
from rllib_sipo.population.progress import markdown_table

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NAME = "chaos"
RUN_TIMEOUT_S = 600
#: A tiny population: ~200-step iterations, 30-step episodes, small networks (seconds per policy).
EXPERIMENT = {
    "run": "SIPO",
    "env": "Navigation2D",
    "stop": {"num_env_steps_sampled_lifetime": 600},
    "checkpoint_config": {"checkpoint_frequency": 1, "num_to_keep": 2},
    "config": {
        "env_config": {"num_landmarks": 3, "max_episode_steps": 30},
        "num_env_runners": 0,
        "train_batch_size_per_learner": 200,
        "minibatch_size": 100,
        "num_epochs": 1,
        "model_config": {"fcnet_hiddens": [16, 16]},
        "diversity_features": [0, 1],
        "state_stack": 1,
        "intrinsic_reward_at": "episode_end",
        "rbf_reward_form": "paper",
        "feature_normalization": "none",
        "delta": -0.1,
    },
    "sipo": {"num_policies": 2, "archive_episodes": 40},
}
SIGNALS = {"KILL": signal.SIGKILL, "INT": signal.SIGINT, "TERM": signal.SIGTERM}


def command(experiment_file: str, storage: str, num_cpus: int) -> List[str]:
    return [
        sys.executable,
        "-m",
        "rllib_sipo",
        "train",
        "file",
        experiment_file,
        "--storage-path",
        storage,
        "--num-cpus",
        str(num_cpus),
        "--verbose",
        "0",
    ]


def load_manifest(run_dir: str) -> Optional[Dict[str, Any]]:
    try:
        with open(os.path.join(run_dir, M.MANIFEST_FILE)) as handle:
            return json.load(handle)
    except (OSError, ValueError):
        return None


def phase(run_dir: str) -> str:
    """What the driver was doing, from the manifest: the first unfinished policy and its status."""
    manifest = load_manifest(run_dir)
    if manifest is None:
        return "starting (no manifest)"
    for record in manifest.get(M.POLICIES, []):
        if record.get(M.STATUS) != M.STATUS_FINISHED:
            doing = {M.STATUS_RUNNING: "training", M.STATUS_TRAINED: "collecting its archive"}
            return f"policy {record[M.POLICY]} {doing.get(record.get(M.STATUS), record.get(M.STATUS))}"
    finished = len(manifest.get(M.POLICIES, []))
    return f"{finished} finished, starting the next" if finished < EXPERIMENT["sipo"]["num_policies"] else "finishing"


def file_digest(path: str) -> str:
    with open(path, "rb") as handle:
        return hashlib.sha256(handle.read()).hexdigest()


def finished_snapshot(run_dir: str) -> Dict[int, Dict[str, Any]]:
    """The finished records and their archive files' digests (what must never change again)."""
    manifest = load_manifest(run_dir) or {}
    snapshot = {}
    for record in manifest.get(M.POLICIES, []):
        if record.get(M.STATUS) == M.STATUS_FINISHED:
            digest = file_digest(os.path.join(run_dir, record[M.ARCHIVE_PATH]))
            snapshot[record[M.POLICY]] = {"record": record, "archive": digest}
    return snapshot


def run_to_exit(cmd: List[str], log_path: str) -> subprocess.CompletedProcess:
    with open(log_path, "w") as log:
        return subprocess.run(cmd, cwd=REPO, stdout=log, stderr=subprocess.STDOUT, timeout=RUN_TIMEOUT_S)


def interrupted_run(cmd: List[str], run_dir: str, signal_number: int, at_s: float, log_path: str):
    """Starts ``cmd`` in its own process group, signals the group after ``at_s`` seconds."""
    with open(log_path, "w") as log:
        process = subprocess.Popen(cmd, cwd=REPO, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        deadline = time.time() + at_s
        while process.poll() is None and time.time() < deadline:
            time.sleep(0.05)
        if process.poll() is not None:
            return process.returncode, "ended before the signal", {}
        doing = phase(run_dir)
        snapshot = finished_snapshot(run_dir)
        os.killpg(process.pid, signal_number)
        try:
            process.wait(timeout=RUN_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
            return "hung", doing, snapshot
    return process.returncode, doing, snapshot


def check_final(run_dir: str, before: Dict[int, Dict[str, Any]]) -> List[str]:
    problems = []
    manifest = load_manifest(run_dir)
    if manifest is None:
        return ["no manifest after the rerun"]
    records = {r[M.POLICY]: r for r in manifest.get(M.POLICIES, [])}
    for index in range(1, EXPERIMENT["sipo"]["num_policies"] + 1):
        record = records.get(index)
        if not record or record.get(M.STATUS) != M.STATUS_FINISHED:
            problems.append(f"policy {index} not finished")
            continue
        path = os.path.join(run_dir, record[M.ARCHIVE_PATH])
        try:
            archive = read_archive(path)
        except ArchiveError as error:
            problems.append(f"policy {index}: {error}")
            continue
        if archive.metadata.checksum != record.get(M.ARCHIVE_CHECKSUM):
            problems.append(f"policy {index}: archive checksum differs from the manifest's")
    for index, kept in before.items():
        if records.get(index) != kept["record"]:
            problems.append(f"policy {index} was finished before the signal but its record changed (retrained?)")
        elif file_digest(os.path.join(run_dir, kept["record"][M.ARCHIVE_PATH])) != kept["archive"]:
            problems.append(f"policy {index}'s archive file changed after it was finished")
    return problems


def rerun_summary(run_dir: str, sessions_before: int) -> str:
    """Events the rerun(s) added, per policy (e.g. '1: skipped; 2: resumed, trained, ...')."""
    manifest = load_manifest(run_dir) or {}
    finished_before = set()
    sessions = manifest.get(M.SESSIONS, [])
    if len(sessions) > sessions_before:
        finished_before = set(sessions[sessions_before].get(M.SESSION_FINISHED_BEFORE, []))
    parts = []
    for record in manifest.get(M.POLICIES, []):
        if record[M.POLICY] in finished_before:
            parts.append(f"{record[M.POLICY]}: kept")
            continue
        events = [e[M.EVENT_NAME] for e in record.get(M.EVENTS, [])]
        interesting = [e for e in events if e in (M.EVENT_RESUMED, M.EVENT_RESTARTED, M.EVENT_ARCHIVE_ADOPTED)]
        parts.append(f"{record[M.POLICY]}: {'+'.join(interesting) or 'trained'}")
    return "; ".join(parts)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=20, help="number of interrupted runs (default 20)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the signal and moment draws")
    parser.add_argument(
        "--signals", default="KILL,INT,TERM", help="signals to draw from (default KILL,INT,TERM), e.g. KILL,INT"
    )
    parser.add_argument("--num-cpus", type=int, default=2, help="CPUs of each run's local Ray")
    parser.add_argument("--workdir", default=None, help="keep the run directories here (default: a temp dir)")
    parser.add_argument("--markdown", default=None, help="also write the table to this markdown file")
    args = parser.parse_args(argv)
    rng = random.Random(args.seed)
    names = [s.strip().upper() for s in args.signals.split(",") if s.strip()]
    workdir = args.workdir or tempfile.mkdtemp(prefix="sipo-chaos-")
    os.makedirs(workdir, exist_ok=True)
    experiment_file = os.path.join(workdir, "chaos.yaml")
    with open(experiment_file, "w") as handle:
        yaml.safe_dump({NAME: EXPERIMENT}, handle)

    # An uninterrupted run: how long the whole population takes (the range of the kill moments).
    started = time.time()
    baseline = run_to_exit(
        command(experiment_file, os.path.join(workdir, "baseline"), args.num_cpus),
        os.path.join(workdir, "baseline.log"),
    )
    duration = time.time() - started
    if baseline.returncode != 0:
        print(f"the uninterrupted run failed (exit {baseline.returncode}); see {workdir}/baseline.log")
        return 1
    print(f"uninterrupted run: {duration:.1f} s; trials draw the signal moment uniformly in [0, {duration:.1f}) s")

    headers = ["trial", "signal", "at (s)", "driver was", "signalled run", "rerun", "rerun did", "result"]
    rows, failures = [], 0
    for trial in range(1, args.trials + 1):
        name = rng.choice(names)
        at_s = rng.uniform(0.0, duration)
        storage = os.path.join(workdir, f"trial_{trial}")
        run_dir = os.path.join(storage, NAME)
        cmd = command(experiment_file, storage, args.num_cpus)
        log = os.path.join(workdir, f"trial_{trial}")
        code, doing, before = interrupted_run(cmd, run_dir, SIGNALS[name], at_s, log + ".signalled.log")
        problems = []
        if name == "INT" and code not in (130, 0):
            problems.append(f"SIGINT gave exit {code}, not 130")
        if name == "TERM" and code not in (143, 0):
            problems.append(f"SIGTERM gave exit {code}, not 143")
        if name in ("INT", "TERM") and code in (130, 143):
            with open(log + ".signalled.log") as handle:
                if "rerun the same command to resume" not in handle.read().lower():
                    problems.append("no 'rerun to resume' message")
        sessions_before = len((load_manifest(run_dir) or {}).get(M.SESSIONS, []))
        rerun_codes = []
        for attempt in range(3):
            rerun = run_to_exit(cmd, f"{log}.rerun{attempt}.log")
            rerun_codes.append(rerun.returncode)
            if rerun.returncode == 0:
                break
        if rerun_codes[-1] != 0:
            problems.append(f"rerun exit {rerun_codes}")
        problems += check_final(run_dir, before)
        failures += bool(problems)
        rows.append(
            [
                str(trial),
                f"SIG{name}",
                f"{at_s:.1f}",
                doing,
                str(code),
                ",".join(map(str, rerun_codes)),
                rerun_summary(run_dir, sessions_before),
                "ok" if not problems else "FAIL: " + "; ".join(problems)[:200],
            ]
        )
        print(f"trial {trial}: " + " | ".join(rows[-1]), flush=True)
        if args.markdown:  # after every trial, so a run stopped part way keeps its rows
            with open(args.markdown, "w") as handle:
                handle.write(markdown_table(headers, rows) + "\n")
    table = markdown_table(headers, rows)
    print()
    print(table)
    summary = f"{args.trials - failures}/{args.trials} trials recovered completely (run directories in {workdir})"
    print(summary)
    if args.markdown:
        with open(args.markdown, "w") as handle:
            handle.write(table + "\n\n" + summary + "\n")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
