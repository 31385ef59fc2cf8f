"""Throughput of the intrinsic-reward computation (issue "Performance: fast intrinsic rewards").

Measures, in states per second, for batches of N states against an archive of M states of dimension d:

- ``RBF log`` / ``RBF paper``: :func:`rllib_sipo.diversity.rbf_intrinsic_reward` in both forms (Eq. 7),
  with its default chunking, validation included.
- ``WD``: the Wasserstein critic (Eq. 8) forward over the batch and over the whole archive plus the
  paper-form reward; a connector can cache the archive mean between critic updates, which would
  leave only the batch forward.
- ``naive``: a per-state Python loop, ``exp(-((archive - s) ** 2).sum(1) / (2 sigma2)).mean()`` with torch
  ops per state, timed on a few states and EXTRAPOLATED linearly to N (labelled in the table).

and compares the RBF time with two machine references of the same shape, both timed here:

- ``matmul``: ``states @ archive.T`` alone, into a preallocated buffer, blocked over the archive (the
  full ``N x M`` product does not fit memory for the larger points), best of the block shapes tried
  (``BOUND_BLOCKS``).
- ``bound``: ``matmul`` plus the work no RBF implementation can skip: one ``exp`` per state-archive
  pair (in place) and one row sum, again best of the block shapes. It does not include the squared
  norms, the clamp at 0, the logsumexp shift or the final log, which ``rbf_log_mean_kernel`` adds.

Ratios are ours / reference (1.0 = as fast as the reference; the issue's target is RBF within 3x of the
bound at N=4096, M=16384, d=72).

Peak memory. On CPU each point runs in a fresh subprocess: it builds the inputs, reads its current RSS
(``/proc/self/statm``), runs the RBF reward once, and reports ``ru_maxrss`` minus that RSS: the measured
extra peak resident memory of one call (what the OS saw, so allocator caching and page granularity are
included). Beside it, ``model`` is the footprint the code implies: the ``state_chunk_size x chunk_size``
logit block plus the centred and augmented copies of states and archive. On GPU the measured column is
``torch.cuda.max_memory_allocated`` minus the allocation before the call.

The module under test is loaded from ``rllib_sipo/diversity.py`` by file path: it is pure torch, and
importing the ``rllib_sipo`` package would import Ray in every worker process.

Usage::

    python benchmarks/intrinsic_reward.py --quick                    # < 1 minute on 2 CPU cores
    python benchmarks/intrinsic_reward.py --tune                     # chunk-size sweep at 4096 x 16384 x 72
    python benchmarks/intrinsic_reward.py --csv out.csv --markdown out.md
    python benchmarks/intrinsic_reward.py --device cuda --grid product
"""

from __future__ import annotations

import argparse
import csv
import functools
import importlib.util
import inspect
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[1]
BATCH_SIZES = (4096, 16384, 65536)
ARCHIVE_SIZES = (1024, 16384, 100_000)
FEATURE_DIMS = (18, 72, 200)
#: The issue's reference point: GRF features, 18 x 4 stacked = 72 dims.
TARGET = (4096, 16384, 72)
QUICK_GRID = ((4096, 1024, 18), TARGET, (16384, 16384, 200))
TUNE_CHUNKS = (1024, 2048, 4096, 8192, 16384)
TUNE_STATE_CHUNKS = (None, 256, 512, 1024, 2048, 4096)
BOUND_BLOCKS = ((1024, 1024), (1024, 4096), (None, 1024))
NAIVE_STATES = 32
MIN_ROUNDS = 5
MIN_SECONDS = 1.0
MAX_ROUNDS = 20


def load_diversity():
    spec = importlib.util.spec_from_file_location("rllib_sipo_diversity", REPO / "rllib_sipo" / "diversity.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


D = load_diversity()


def synchronize(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def best_seconds(fns: dict, device: torch.device, min_rounds: int = MIN_ROUNDS) -> dict:
    """Fastest wall time of each callable in ``fns``, timed in interleaved rounds after one warm-up round.

    Rounds run every callable once, in turn, until there are ``min_rounds`` rounds and MIN_SECONDS in
    total (more rounds stop at MAX_ROUNDS). Interleaving gives the candidates and their references the
    same share of any load from other processes; the minimum, not the median, because such load only
    ever adds time (the convention of ``timeit``).
    """
    for fn in fns.values():
        fn()
    synchronize(device)
    times: dict = {name: [] for name in fns}
    elapsed, rounds = 0.0, 0
    while rounds < min_rounds or (elapsed < MIN_SECONDS and rounds < MAX_ROUNDS):
        for name, fn in fns.items():
            start = time.perf_counter()
            fn()
            synchronize(device)
            times[name].append(time.perf_counter() - start)
            elapsed += times[name][-1]
        rounds += 1
    return {name: min(values) for name, values in times.items()}


def make_inputs(n: int, m: int, d: int, device: torch.device, dtype: torch.dtype, seed: int = 0):
    """Features uniform in [-1, 1] (the authors' min-max normalization); archive shifted so kernels vary."""
    generator = torch.Generator(device="cpu").manual_seed(seed)
    states = torch.rand(n, d, generator=generator, dtype=dtype).mul_(2).sub_(1).to(device)
    archive = torch.rand(m, d, generator=generator, dtype=dtype).mul_(2).sub_(1).add_(0.1).to(device)
    return states, archive


def block_shapes(n: int, m: int, shapes) -> list[tuple[int, int]]:
    return sorted({(n if rows is None else min(rows, n), min(cols, m)) for rows, cols in shapes})


def blocked(states, archive, rows: int, cols: int, with_exp: bool):
    buffer = states.new_empty(rows * cols)

    def run():
        for col in range(0, archive.shape[0], cols):
            chunk = archive[col : col + cols]
            for row in range(0, states.shape[0], rows):
                s = states[row : row + rows]
                out = torch.mm(s, chunk.T, out=buffer[: s.shape[0] * chunk.shape[0]].view(s.shape[0], -1))
                if with_exp:
                    out.exp_().sum(1)

    return run


def reference_fns(states, archive) -> dict:
    """The ``matmul`` and ``bound`` references at each block shape tried, keyed (kind, rows, cols).

    The states are scaled by ``1 / d`` first (outside the timing) so that ``exp`` sees values in about
    ``[-1.2, 1.2]``, as it would see logits in a sane range: no overflow to inf, no denormals.
    """
    n, m = states.shape[0], archive.shape[0]
    states = states / states.shape[1]
    return {
        (kind, rows, cols): blocked(states, archive, rows, cols, with_exp=kind == "bound")
        for kind in ("matmul", "bound")
        for rows, cols in block_shapes(n, m, BOUND_BLOCKS)
    }


def best_reference(times: dict, kind: str) -> float:
    return min(seconds for key, seconds in times.items() if isinstance(key, tuple) and key[0] == kind)


def naive_fn(states, archive, sigma2: float):
    subset = states[:NAIVE_STATES]

    def run():
        for s in subset:
            torch.exp(-((archive - s) ** 2).sum(1) / (2 * sigma2)).mean()

    return run, subset.shape[0]


def model_bytes(n: int, m: int, d: int, itemsize: int) -> int:
    """Approximate footprint implied by rbf_log_mean_kernel with its default chunks.

    The augmented copies of states and archive ((N + M) x (d + 2)) live throughout; on top of them, first
    the centred copies and one temporary while building them (about 2 (N + M) d), later the logit block.
    """
    defaults = inspect.signature(D.rbf_log_mean_kernel).parameters
    rows = n if defaults["state_chunk_size"].default is None else min(defaults["state_chunk_size"].default, n)
    block = rows * min(defaults["chunk_size"].default, m)
    return itemsize * ((n + m) * (d + 2) + max(2 * (n + m) * d, block) + 6 * n)


def current_rss_bytes() -> int:
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def measure_point(
    n: int, m: int, d: int, device_name: str, dtype_name: str, rounds: int = MIN_ROUNDS, naive: bool = True
) -> dict:
    """One grid point; on CPU it is meant to run in a fresh process so the RSS peak belongs to it."""
    device = torch.device(device_name)
    dtype = getattr(torch, dtype_name)
    states, archive = make_inputs(n, m, d, device, dtype)
    sigma2 = D.rbf_sigma2(d)

    def rbf(form):
        return lambda: D.rbf_intrinsic_reward(states, archive, sigma2=sigma2, form=form)

    warm_states, warm_archive = make_inputs(8, 8, d, device, dtype, seed=1)
    D.rbf_intrinsic_reward(warm_states, warm_archive, sigma2=sigma2, form="log")
    if device.type == "cuda":
        synchronize(device)
        torch.cuda.reset_peak_memory_stats(device)
        before = torch.cuda.memory_allocated(device)
        rbf("log")()
        synchronize(device)
        peak = torch.cuda.max_memory_allocated(device) - before
        memory_how = "cuda max_memory_allocated"
    else:
        before = current_rss_bytes()
        rbf("log")()
        peak = max(0, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 - before)
        memory_how = "ru_maxrss - rss before"

    torch.manual_seed(0)
    critic = D.WassersteinCritic(d).to(device=device, dtype=dtype)
    D.clip_critic_weights_(critic, D.WD_WEIGHT_CLIP)

    def wd():
        with torch.no_grad():
            D.wd_intrinsic_reward(critic(states), None, critic(archive).mean(), form="paper")

    fns = {"rbf_log": rbf("log"), "rbf_paper": rbf("paper"), "wd": wd, **reference_fns(states, archive)}
    if naive:
        fns["naive"], naive_states = naive_fn(states, archive, sigma2)
    times = best_seconds(fns, device, rounds)
    row = {
        "device": device_name,
        "dtype": dtype_name,
        "threads": torch.get_num_threads(),
        "batch": n,
        "archive": m,
        "dim": d,
        "rbf_log_s": times["rbf_log"],
        "rbf_paper_s": times["rbf_paper"],
        "wd_s": times["wd"],
        "matmul_s": best_reference(times, "matmul"),
        "bound_s": best_reference(times, "bound"),
        "peak_mib": peak / 2**20,
        "model_mib": model_bytes(n, m, d, states.element_size()) / 2**20,
        "memory_how": memory_how,
    }
    if naive:
        row["naive_states_per_s"], row["naive_measured_on"] = naive_states / times["naive"], naive_states
    return row


def run_point_in_subprocess(n, m, d, device_name, dtype_name, rounds) -> dict:
    spec = json.dumps({"n": n, "m": m, "d": d, "device_name": device_name, "dtype_name": dtype_name, "rounds": rounds})
    result = subprocess.run([sys.executable, __file__, "--worker", spec], capture_output=True, text=True, check=False)
    if result.returncode != 0:
        raise RuntimeError(f"worker for {spec} failed:\n{result.stderr}")
    return json.loads(result.stdout.strip().splitlines()[-1])


def grid(kind: str) -> list[tuple[int, int, int]]:
    if kind == "quick":
        return list(QUICK_GRID)
    if kind == "product":
        return [(n, m, d) for n in BATCH_SIZES for m in ARCHIVE_SIZES for d in FEATURE_DIMS]
    n0, m0, d0 = TARGET
    points = [(n, m0, d0) for n in BATCH_SIZES] + [(n0, m, d0) for m in ARCHIVE_SIZES]
    points += [(n0, m0, d) for d in FEATURE_DIMS]
    return sorted(set(points), key=points.index)


def tune(device_name: str, dtype_name: str, rounds: int = MIN_ROUNDS, point=TARGET) -> list[dict]:
    """Chunk-size sweep at one point: archive chunk x state chunk (None = archive chunking only)."""
    device = torch.device(device_name)
    n, m, d = point
    states, archive = make_inputs(n, m, d, device, getattr(torch, dtype_name))
    sigma2 = D.rbf_sigma2(d)
    fns = reference_fns(states, archive)
    for chunk in TUNE_CHUNKS:
        for state_chunk in TUNE_STATE_CHUNKS:
            fns[chunk, state_chunk] = functools.partial(
                D.rbf_log_mean_kernel, states, archive, sigma2=sigma2, chunk_size=chunk, state_chunk_size=state_chunk
            )
    times = best_seconds(fns, device, rounds)
    bound = best_reference(times, "bound")
    rows = []
    for chunk in TUNE_CHUNKS:
        for state_chunk in TUNE_STATE_CHUNKS:
            block_rows = n if state_chunk is None else min(state_chunk, n)
            rows.append(
                {
                    "device": device_name,
                    "chunk_size": chunk,
                    "state_chunk_size": "all" if state_chunk is None else state_chunk,
                    "block_mib": min(chunk, m) * block_rows * states.element_size() / 2**20,
                    "ms": 1e3 * times[chunk, state_chunk],
                    "ratio_to_bound": times[chunk, state_chunk] / bound,
                    "bound_ms": 1e3 * bound,
                }
            )
    return rows


def fmt_rate(value: float) -> str:
    if value >= 1e6:
        return f"{value / 1e6:.2f}M"
    return f"{value / 1e3:.1f}k" if value >= 1e4 else f"{value:.0f}"


def results_table(rows: list[dict]) -> str:
    header = (
        "| device | N | M | d | RBF log states/s | RBF paper states/s | WD states/s | naive loop states/s (extrapolated) "
        "| RBF log ms | matmul ms | bound ms | ours/matmul | ours/bound | peak MiB (measured) | model MiB |"
    )
    lines = [header, "|" + "---|" * (header.count("|") - 1)]
    for r in rows:
        n = r["batch"]
        naive = r.get("naive_states_per_s")
        naive_cell = f"{fmt_rate(naive)} (from {r['naive_measured_on']})" if naive else "-"
        lines.append(
            f"| {r['device']} | {n} | {r['archive']} | {r['dim']} | {fmt_rate(n / r['rbf_log_s'])} "
            f"| {fmt_rate(n / r['rbf_paper_s'])} | {fmt_rate(n / r['wd_s'])} | {naive_cell} "
            f"| {1e3 * r['rbf_log_s']:.1f} | {1e3 * r['matmul_s']:.1f} | {1e3 * r['bound_s']:.1f} "
            f"| {r['rbf_log_s'] / r['matmul_s']:.2f} | {r['rbf_log_s'] / r['bound_s']:.2f} "
            f"| {r['peak_mib']:.0f} | {r['model_mib']:.0f} |"
        )
    return "\n".join(lines)


def tune_table(rows: list[dict]) -> str:
    lines = [
        "| device | chunk_size (archive rows) | state_chunk_size | block MiB | RBF kernel ms | ours/bound |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['device']} | {r['chunk_size']} | {r['state_chunk_size']} | {r['block_mib']:.0f} "
            f"| {r['ms']:.1f} | {r['ratio_to_bound']:.2f} |"
        )
    return "\n".join(lines)


def machine_line(devices: list[str], dtype_name: str, start_load: float) -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            cpu = next(line.split(":", 1)[1].strip() for line in cpuinfo if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    parts = [
        f"torch {torch.__version__}",
        f"CPU {cpu}, {os.cpu_count()} cores, {torch.get_num_threads()} torch threads",
    ]
    if "cuda" in devices:
        parts.append(f"GPU {torch.cuda.get_device_name(0)}")
    parts.append(f"dtype {dtype_name}")
    parts.append(f"1-min load average {start_load:.1f} at start, {os.getloadavg()[0]:.1f} at end")
    return "; ".join(parts)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--device",
        choices=("auto", "cpu", "cuda"),
        default="auto",
        help="auto = CPU, plus CUDA when torch.cuda.is_available()",
    )
    parser.add_argument("--quick", action="store_true", help=f"small grid {QUICK_GRID} (< 1 minute on 2 cores)")
    parser.add_argument(
        "--grid",
        choices=("axes", "product"),
        default="axes",
        help="axes: vary N, M, d one at a time around 4096 x 16384 x 72; product: all 27 points",
    )
    parser.add_argument("--tune", action="store_true", help="also sweep chunk sizes at 4096 x 16384 x 72")
    parser.add_argument("--dtype", choices=("float32", "float64"), default="float32")
    parser.add_argument("--csv", type=Path, help="write the grid results as CSV")
    parser.add_argument("--markdown", type=Path, help="write the printed tables as markdown")
    parser.add_argument(
        "--rounds",
        type=int,
        default=MIN_ROUNDS,
        help="minimum timing rounds per point; raise it on a loaded machine (min over rounds)",
    )
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)

    if args.worker:
        print(json.dumps(measure_point(**json.loads(args.worker))))
        return

    if args.device == "auto":
        devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    elif args.device == "cuda" and not torch.cuda.is_available():
        parser.error("--device cuda: torch.cuda.is_available() is False on this machine; use --device cpu.")
    else:
        devices = [args.device]

    start_load = os.getloadavg()[0]
    points = grid("quick" if args.quick else args.grid)
    rows = []
    for device_name in devices:
        for n, m, d in points:
            if device_name == "cpu":
                row = run_point_in_subprocess(n, m, d, device_name, args.dtype, args.rounds)
            else:
                row = measure_point(n, m, d, device_name, args.dtype, args.rounds)
            rows.append(row)
            print(f"measured {device_name} N={n} M={m} d={d}: RBF log {1e3 * row['rbf_log_s']:.1f} ms", file=sys.stderr)

    sections = [
        f"Intrinsic-reward throughput ({machine_line(devices, args.dtype, start_load)}).",
        f"Times are the fastest of >= {args.rounds} interleaved rounds; "
        "'naive' is a per-state Python loop timed on the first states and extrapolated; "
        "'bound' = blocked matmul + in-place exp + row sum; peak MiB measured as "
        f"{', '.join(sorted({r['memory_how'] for r in rows}))}; model = logit block + input copies.",
        results_table(rows),
    ]
    if args.tune:
        tune_rows = [row for device_name in devices for row in tune(device_name, args.dtype, args.rounds)]
        sections += [f"Chunk-size sweep at N, M, d = {TARGET} (RBF kernel only):", tune_table(tune_rows)]
    text = "\n\n".join(sections)
    print(text)
    if args.markdown:
        args.markdown.write_text(text + "\n")
    if args.csv:
        with args.csv.open("w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=sorted({key for row in rows for key in row}))
            writer.writeheader()
            writer.writerows(rows)


if __name__ == "__main__":
    main()
