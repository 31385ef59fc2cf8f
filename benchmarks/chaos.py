"""Chaos: stop a tiny population's driver at random moments and check that the rerun finishes it intact.

Each trial trains a fresh 2-policy Navigation2D population with ``rllib-sipo train`` (a real
process, Ray and Tune included) and stops it one of four ways, drawn at random:

* SIGKILL to its whole process group (a crash, an OOM kill), SIGINT to its process group (Ctrl-C in a
  terminal) or SIGTERM to its process group (``timeout``, ``kill -TERM -PGID``, systemd and batch
  schedulers), at a moment drawn uniformly over an uninterrupted run's duration. Where the run finished
  before that moment (the machine got faster than the estimate), the finished run's duration becomes the
  estimate and the trial starts over in a fresh directory with a new moment, up to
  ``MAX_SIGNAL_DRAWS`` times, so every signal trial stops a run that was still going;
* FULL, a disk that fills up: the run directory lies on a real tmpfs of a size drawn uniformly between
  2% and 95% of what the uninterrupted run wrote, so some write (a Tune checkpoint, Tune's experiment
  state, a result line, the manifest, an archive) fails with ENOSPC part-way through, wherever the size
  puts it. The tmpfs is mounted in a private mount namespace of the run (``unshare --user
  --map-root-user --mount``: no root needed where the kernel allows user namespaces); when the run has
  exited, its run directory is copied to the same path on the real disk, as if space had been freed.

Then it reruns the same command until it exits 0. It checks:

* the stopped run's exit status (SIGINT: 130 and SIGTERM: 143, with "rerun ... to resume"; SIGKILL: -9;
  FULL: 1 with the one-paragraph "rllib-sipo: disk full:" message as the command's last word);
* the rerun finishes every policy (exit 0, every manifest record ``finished``);
* no finished policy was retrained: every record that was ``finished`` when the signal came is
  unchanged after the rerun, and so is its archive file (same bytes);
* every archive verifies whole (``read_archive``) and has the checksum its record holds.

It prints one row per trial (kind, moment or disk size, what the driver was doing then, exit
statuses, what the rerun did) and a summary line, and exits 1 if any trial failed::

    python benchmarks/chaos.py                    # 20 trials (about 45 minutes on 2 cores)
    python benchmarks/chaos.py --trials 3 --seed 2 --signals KILL,INT,FULL
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import random
import shutil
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
#: Fresh runs a signal trial may start before one is still going at its drawn moment.
MAX_SIGNAL_DRAWS = 4
ENDED_BEFORE_SIGNAL = "ended before the signal"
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
FULL = "FULL"
KINDS = (*SIGNALS, FULL)
#: The range of a FULL trial's disk size, as fractions of what the uninterrupted run wrote.
FULL_SIZE_RANGE = (0.02, 0.95)
PAGE = 4096
#: Runs the command on a tmpfs of $3 bytes mounted at the storage path $1, in the private mount namespace
#: of `unshare`; when it exits, copies the run directory out through $2 to the same path on the real disk.
FULL_DISK_SCRIPT = r"""
storage=$1; stage=$2; size=$3; log=$4; shift 4
mount -t tmpfs -o "size=$size,mode=0755" sipo-chaos-full "$storage" || exit 90
"$@" > "$log" 2>&1; code=$?
mkdir -p "$stage" && cp -a "$storage/." "$stage/" && umount -l "$storage" && cp -a "$stage/." "$storage/" \
  && rm -rf "$stage" || exit 91
exit $code
"""
UNSHARE = ["unshare", "--user", "--map-root-user", "--mount"]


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
            return process.returncode, ENDED_BEFORE_SIGNAL, {}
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


def disk_footprint(directory: str) -> int:
    """Bytes the files under ``directory`` take on disk (allocated blocks, as tmpfs counts them)."""
    total = 0
    for parent, _, names in os.walk(directory):
        for name in names:
            total += os.lstat(os.path.join(parent, name)).st_blocks * 512
    return total


def full_disk_unavailable() -> Optional[str]:
    """Why a FULL trial cannot run here (no ``unshare``, or no tmpfs in a user namespace), or None."""
    probe = tempfile.mkdtemp(prefix="sipo-chaos-probe-")
    try:
        result = subprocess.run(
            [*UNSHARE, "sh", "-c", 'mount -t tmpfs -o size=64k probe "$1" && umount "$1"', "sh", probe],
            capture_output=True,
            text=True,
            timeout=30,
        )
    except (OSError, subprocess.TimeoutExpired) as error:
        return f"{' '.join(UNSHARE)} cannot run ({error})"
    finally:
        os.rmdir(probe)
    if result.returncode != 0:
        return f"{' '.join(UNSHARE)} cannot mount a tmpfs here ({result.stderr.strip() or result.returncode})"
    return None


def full_disk_run(cmd: List[str], storage: str, run_dir: str, size: int, log_path: str):
    """Runs ``cmd`` with ``storage`` on a tmpfs of ``size`` bytes (see :data:`FULL_DISK_SCRIPT`); returns
    its exit status, what the driver was doing when it stopped, and the policies finished by then."""
    os.makedirs(storage, exist_ok=True)
    script = [*UNSHARE, "sh", "-c", FULL_DISK_SCRIPT, "sh", storage, storage + ".stage", str(size), log_path, *cmd]
    process = subprocess.Popen(script, cwd=REPO, start_new_session=True)
    try:
        process.wait(timeout=RUN_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait()
        return "hung", phase(run_dir), finished_snapshot(run_dir)
    return process.returncode, phase(run_dir), finished_snapshot(run_dir)


def last_word(log_path: str) -> str:
    """The command's own last line (``rllib-sipo: ...``) in a run's log."""
    with open(log_path, errors="replace") as handle:
        lines = [line for line in handle.read().splitlines() if line.startswith("rllib-sipo: ")]
    return lines[-1] if lines else ""


def check_stopped(name: str, code: Any, log_path: str) -> List[str]:
    """What is wrong with how the stopped run ended (its exit status and its last message)."""
    problems = []
    if name == "INT" and code not in (130, 0):
        problems.append(f"SIGINT gave exit {code}, not 130")
    if name == "TERM" and code not in (143, 0):
        problems.append(f"SIGTERM gave exit {code}, not 143")
    if name in ("INT", "TERM") and code in (130, 143):
        with open(log_path) as handle:
            if "rerun the same command to resume" not in handle.read().lower():
                problems.append("no 'rerun to resume' message")
    if name == FULL and code != 0:
        word = last_word(log_path)
        if code != 1:
            problems.append(f"a full disk gave exit {code}, not 1")
        if not word.startswith("rllib-sipo: disk full: No space left on device while writing") or "free" not in word:
            problems.append(f"the last message is not the disk-full one: {word[:120]!r}")
    return problems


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


def run_provenance(argv, started: float, duration: float, footprint: int) -> str:
    """One paragraph for the results page: the command, the commit, the machine and its load, and when."""
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True)
    load = " ".join(f"{x:.1f}" for x in os.getloadavg())
    args = " ".join(sys.argv[1:] if argv is None else argv)
    when = time.strftime("%Y-%m-%d %H:%M", time.gmtime(started)) + time.strftime(" to %H:%M UTC", time.gmtime())
    return (
        f"`python benchmarks/chaos.py {args}` at commit `{commit.stdout.strip() or 'unknown'}`, {when}, on "
        f"{os.cpu_count()} cores (load average at the end {load}); the uninterrupted run took {duration:.1f} s and "
        f"wrote {footprint / 2**20:.2f} MiB."
    )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=20, help="number of interrupted runs (default 20)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the signal and moment draws")
    parser.add_argument(
        "--signals",
        default=None,
        help=f"trial kinds to draw from: signals and FULL, a disk that fills up (default {','.join(KINDS)}, without "
        "FULL where no tmpfs can be mounted in a user namespace), e.g. KILL,INT",
    )
    parser.add_argument("--num-cpus", type=int, default=2, help="CPUs of each run's local Ray")
    parser.add_argument("--workdir", default=None, help="keep the run directories here (default: a temp dir)")
    parser.add_argument("--markdown", default=None, help="also write the table to this markdown file")
    args = parser.parse_args(argv)
    rng = random.Random(args.seed)
    names = [s.strip().upper() for s in (args.signals or ",".join(KINDS)).split(",") if s.strip()]
    unknown = [n for n in names if n not in KINDS]
    if unknown or not names:
        parser.error(f"--signals={args.signals!r}: {unknown or 'nothing'} is not a trial kind; pick from {KINDS}")
    unavailable = full_disk_unavailable() if FULL in names else None
    if unavailable and args.signals:
        parser.error(f"--signals names {FULL}, but {unavailable}. Fix: drop {FULL}, or run where user namespaces work")
    if unavailable:
        names.remove(FULL)
        print(f"no {FULL} trials: {unavailable}", flush=True)
    workdir = args.workdir or tempfile.mkdtemp(prefix="sipo-chaos-")
    os.makedirs(workdir, exist_ok=True)
    experiment_file = os.path.join(workdir, "chaos.yaml")
    with open(experiment_file, "w") as handle:
        yaml.safe_dump({NAME: EXPERIMENT}, handle)

    # An uninterrupted run: how long the whole population takes (the range of the kill moments).
    started = benchmark_started = time.time()
    baseline = run_to_exit(
        command(experiment_file, os.path.join(workdir, "baseline"), args.num_cpus),
        os.path.join(workdir, "baseline.log"),
    )
    duration = baseline_s = time.time() - started
    if baseline.returncode != 0:
        print(f"the uninterrupted run failed (exit {baseline.returncode}); see {workdir}/baseline.log")
        return 1
    footprint = disk_footprint(os.path.join(workdir, "baseline", NAME))
    low, high = (int(f * footprint) for f in FULL_SIZE_RANGE)
    print(
        f"uninterrupted run: {duration:.1f} s, {footprint / 2**20:.2f} MiB on disk; signals come uniformly in "
        f"[0, {duration:.1f}) s, a full disk has a size drawn uniformly in [{low >> 10}, {high >> 10}] KiB"
    )

    headers = ["trial", "kind", "at", "driver was", "stopped run", "rerun", "rerun did", "result"]
    rows, failures = [], 0
    for trial in range(1, args.trials + 1):
        name = rng.choice(names)
        at_s = rng.uniform(0.0, duration)
        storage = os.path.join(workdir, f"trial_{trial}")
        run_dir = os.path.join(storage, NAME)
        cmd = command(experiment_file, storage, args.num_cpus)
        log = os.path.join(workdir, f"trial_{trial}")
        if name == FULL:
            size = max(PAGE, int(rng.uniform(*FULL_SIZE_RANGE) * footprint) // PAGE * PAGE)
            at = f"disk {size >> 10} KiB"
            code, doing, before = full_disk_run(cmd, storage, run_dir, size, log + ".stopped.log")
        else:
            moments = []
            for _ in range(MAX_SIGNAL_DRAWS):
                moments.append(f"{at_s:.1f} s")
                started = time.time()
                code, doing, before = interrupted_run(cmd, run_dir, SIGNALS[name], at_s, log + ".stopped.log")
                if doing != ENDED_BEFORE_SIGNAL:
                    break
                duration = time.time() - started  # the machine's speed now: the range of the next moment
                shutil.rmtree(storage, ignore_errors=True)
                at_s = rng.uniform(0.0, duration)
            at = " then ".join(moments)
        problems = check_stopped(name, code, log + ".stopped.log")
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
                name if name == FULL else f"SIG{name}",
                at,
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
    provenance = run_provenance(argv, benchmark_started, baseline_s, footprint)
    print()
    print(table)
    summary = f"{args.trials - failures}/{args.trials} trials recovered completely (run directories in {workdir})"
    print(summary)
    if args.markdown:
        with open(args.markdown, "w") as handle:
            handle.write(provenance + "\n\n" + table + "\n\n" + summary + "\n")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
