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

The module under test is :mod:`rllib_sipo.diversity`, the math layer: pure torch, so the worker
processes import no Ray.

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
import inspect
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

from rllib_sipo import diversity as D  # pure torch: no Ray is imported
from rllib_sipo.archives.format import read_archive
from rllib_sipo.diversity.features import minmax_bounds, minmax_normalize
from rllib_sipo.diversity.rbf import rbf_reward_from_log_kernel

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

    coreset = D.build_rbf_coreset(archive, size=D.RBF_CORESET_SIZE)

    def rbf_coreset():
        D.rbf_coreset_intrinsic_reward(states, coreset, sigma2=sigma2, form="log")

    fns = {
        "rbf_log": rbf("log"),
        "rbf_paper": rbf("paper"),
        "rbf_coreset": rbf_coreset,
        "wd": wd,
        **reference_fns(states, archive),
    }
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
        "rbf_coreset_s": times["rbf_coreset"],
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
        "| device | N | M | d | RBF log states/s | RBF paper states/s | RBF coreset states/s | WD states/s "
        "| naive loop states/s (extrapolated) "
        "| RBF log ms | matmul ms | bound ms | ours/matmul | ours/bound | peak MiB (measured) | model MiB |"
    )
    lines = [header, "|" + "---|" * (header.count("|") - 1)]
    for r in rows:
        n = r["batch"]
        naive = r.get("naive_states_per_s")
        naive_cell = f"{fmt_rate(naive)} (from {r['naive_measured_on']})" if naive else "-"
        lines.append(
            f"| {r['device']} | {n} | {r['archive']} | {r['dim']} | {fmt_rate(n / r['rbf_log_s'])} "
            f"| {fmt_rate(n / r['rbf_paper_s'])} | {fmt_rate(n / r['rbf_coreset_s'])} | {fmt_rate(n / r['wd_s'])} "
            f"| {naive_cell} "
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


# --------------------------------------------------------------------------------------------------
# Part "accuracy": the approximations against the exact kernel on real archives (issue 14).
# --------------------------------------------------------------------------------------------------

CORESET_SIZES = (256, 1024, 4096, 16384)
RFF_FREQUENCIES = (1024, 4096, 16384)
#: Query states per (archive, queries) pair: whole episodes of the querying archive, up to this many rows.
MAX_QUERY_STATES = 4000
FORMS = ("paper", "log")


class RandomFourierFeatures:
    """The RFF baseline (Rahimi & Recht 2007) in its lowest-variance form: orthogonal frequencies (Yu et al.
    2016), paired cos/sin features, float64. The archive becomes one mean embedding of 2F numbers, so a
    state costs O(F d) whatever the archive size; the kernel estimate has an *absolute* error ~ 1/sqrt(F).
    Benchmark-only: measured here to show why the package ships the coreset instead (its log-form error)."""

    def __init__(self, archive: torch.Tensor, sigma2: float, frequencies: int, seed: int = 0):
        generator = torch.Generator().manual_seed(seed)
        d = archive.shape[1]
        blocks = [
            torch.linalg.qr(torch.randn(d, d, generator=generator, dtype=torch.float64))[0]
            for _ in range(-(-frequencies // d))
        ]
        norms = torch.randn(frequencies, d, generator=generator, dtype=torch.float64).norm(dim=1)
        self.w = torch.cat(blocks)[:frequencies] * (norms / sigma2**0.5)[:, None]
        projection = archive.double() @ self.w.T
        self.mean_embedding = torch.cat([projection.cos().mean(0), projection.sin().mean(0)])

    def kernel(self, states: torch.Tensor) -> torch.Tensor:
        """``mean_x k(s, x)`` estimated as ``mean_f cos(w_f . (s - x))``; may be <= 0."""
        projection = states.double() @ self.w.T
        return torch.cat([projection.cos(), projection.sin()], dim=1) @ self.mean_embedding / self.w.shape[0]


def rff_reward(kernel: torch.Tensor, form: str) -> torch.Tensor:
    """Both reward forms from an RFF kernel estimate; the log form floors K at 0 (K <= 0 gives -log(eps))."""
    if form == "paper":
        return -kernel
    return -torch.log(kernel.clamp(min=0.0) + D.RBF_LOG_EPS)


def load_archive_set(paths: list[Path]) -> list[dict]:
    """Every archive's features min-max normalized with bounds over all of them (as the learner does), with
    episode ids (multi-agent rows keep one episode per (episode, agent))."""
    archives = [read_archive(str(path)) for path in paths]
    features = [archive.features for archive in archives]
    low, high = minmax_bounds(features)
    out = []
    for path, archive, raw in zip(paths, archives, features):
        table = archive.table
        episode = table.column("episode_id").to_numpy()
        agent = np.asarray(table.column("agent_id").to_pylist()) if "agent_id" in table.column_names else None
        if agent is not None:
            _, agent_code = np.unique(agent, return_inverse=True)
            episode = episode * (agent_code.max() + 1) + agent_code
        out.append(
            {
                "path": path,
                "name": f"{archive.metadata.env_id}/{path.stem}",
                "features": torch.from_numpy(minmax_normalize(raw, low, high).astype(np.float32)),
                "episodes": torch.from_numpy(episode.astype(np.int64)),
            }
        )
    return out


def whole_episodes(queries: dict, max_states: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The first episodes of ``queries`` holding at most ``max_states`` rows (features, episode index)."""
    _, episode_index = torch.unique_consecutive(queries["episodes"], return_inverse=True)
    keep = episode_index < int(episode_index[min(max_states, len(episode_index)) - 1])
    if not bool(keep.any()):
        keep = episode_index == 0
    return queries["features"][keep], episode_index[keep]


def error_row(estimator: str, size, exact: dict, approx: dict, episode_index: torch.Tensor, extra: dict) -> dict:
    row = {**extra, "estimator": estimator, "size": size}
    count = int(episode_index.max()) + 1
    for form in FORMS:
        error = (approx[form].double() - exact[form]).abs()
        d_exact = torch.zeros(count, dtype=torch.float64).index_add_(0, episode_index, exact[form])
        d_approx = torch.zeros(count, dtype=torch.float64).index_add_(0, episode_index, approx[form].double())
        d_error = (d_approx - d_exact).abs()
        row.update(
            {
                f"{form}_D_rel_max": float((d_error / d_exact.abs()).max()),
                f"{form}_max": float(error.max()),
                f"{form}_mean": float(error.mean()),
                f"{form}_D_max": float(d_error.max()),
                f"{form}_D_mean": float(d_error.mean()),
                f"{form}_D_abs_mean": float(d_exact.abs().mean()),
            }
        )
    return row


def accuracy(
    archive_paths: list[Path], device: torch.device, coreset_sizes, rff_frequencies, max_query_states: int
) -> list[dict]:
    """For every (archive j, other archive i) pair of each archive set: the reward of i's states against j."""
    rows = []
    groups: dict = {}
    for path in archive_paths:
        groups.setdefault(path.parent, []).append(path)
    for paths in groups.values():
        archives = load_archive_set(sorted(paths))
        for target in archives:
            archive = target["features"].to(device)
            d = archive.shape[1]
            sigma2 = D.rbf_sigma2(d)
            coresets = {size: D.build_rbf_coreset(archive, size=size) for size in coreset_sizes}
            rffs = {f: RandomFourierFeatures(archive.cpu(), sigma2, f) for f in rff_frequencies}
            for source in archives:
                if source is target:
                    continue
                states, episode_index = whole_episodes(source, max_query_states)
                states32 = states.to(device)
                log_k = D.rbf_log_mean_kernel(states32.double(), archive.double(), sigma2=sigma2)
                exact = {form: rbf_reward_from_log_kernel(log_k, form=form).cpu() for form in FORMS}
                kernel = log_k.exp()
                extra = {
                    "archive": target["name"],
                    "queries": source["name"],
                    "M": len(archive),
                    "distinct": len(torch.unique(archive, dim=0)),
                    "d": d,
                    "N": len(states),
                    "K_min": float(kernel.min()),
                    "K_median": float(kernel.median()),
                    "K_max": float(kernel.max()),
                    "frac_K_below_1e-4": float((kernel < 1e-4).double().mean()),
                }
                exact32 = {
                    form: D.rbf_intrinsic_reward(states32, archive, sigma2=sigma2, form=form).cpu() for form in FORMS
                }
                rows.append(error_row("exact float32", "-", exact, exact32, episode_index, extra))
                for coreset in coresets.values():
                    approx = {
                        form: D.rbf_coreset_intrinsic_reward(states32, coreset, sigma2=sigma2, form=form).cpu()
                        for form in FORMS
                    }
                    rows.append(error_row("coreset", f"C={len(coreset)}", exact, approx, episode_index, extra))
                for size in coreset_sizes:
                    if size < len(archive):  # the default before the coreset: a uniform subsample (archive_max_states)
                        generator = torch.Generator().manual_seed(0)
                        subsample = archive[torch.randperm(len(archive), generator=generator)[:size].to(device)]
                        approx = {
                            form: D.rbf_intrinsic_reward(states32, subsample, sigma2=sigma2, form=form).cpu()
                            for form in FORMS
                        }
                        rows.append(error_row("uniform subsample", f"n={size}", exact, approx, episode_index, extra))
                for frequencies, rff in rffs.items():
                    estimate = rff.kernel(states)
                    approx = {form: rff_reward(estimate, form) for form in FORMS}
                    rows.append(error_row("RFF", f"F={frequencies}", exact, approx, episode_index, extra))
                print(f"accuracy: {source['name']} against {target['name']} done", file=sys.stderr, flush=True)
    return rows


def _worst(group: list[dict], key: str) -> float:
    return max(g[key] for g in group)


def _mean(group: list[dict], key: str) -> float:
    return sum(g[key] for g in group) / len(group)


def accuracy_tables(rows: list[dict]) -> str:
    """Per archive set (env): the worst pair's max error and the mean over pairs of the mean error."""
    pairs = [
        "| archive | queries | M (distinct) | d | N query states | K min | K median | K max | share K < 1e-4 |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    seen = set()
    for r in rows:
        key = (r["archive"], r["queries"])
        if key not in seen:
            seen.add(key)
            pairs.append(
                f"| {r['archive']} | {r['queries']} | {r['M']} ({r['distinct']}) | {r['d']} | {r['N']} | {r['K_min']:.1e} "
                f"| {r['K_median']:.1e} | {r['K_max']:.2f} | {r['frac_K_below_1e-4']:.2f} |"
            )
    header = (
        "| env | estimator | size | paper: max err | paper: mean err | paper D_j: max err | paper D_j: mean err (mean abs D_j) "
        "| paper D_j: max rel err | log: max err | log: mean err | log D_j: max err | log D_j: mean err (mean abs D_j) "
        "| log D_j: max rel err |"
    )
    lines = [header, "|" + "---|" * (header.count("|") - 1)]
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["archive"].split("/")[0], r["estimator"], r["size"]), []).append(r)
    for (env, estimator, _), group in groups.items():
        worst = functools.partial(_worst, group)
        mean = functools.partial(_mean, group)
        sizes = sorted({g["size"] for g in group})
        lines.append(
            f"| {env} | {estimator} | {'/'.join(sizes)} "
            f"| {worst('paper_max'):.1e} | {mean('paper_mean'):.1e} | {worst('paper_D_max'):.2e} "
            f"| {mean('paper_D_mean'):.2e} ({mean('paper_D_abs_mean'):.2f}) | {worst('paper_D_rel_max'):.1e} "
            f"| {worst('log_max'):.3f} | {mean('log_mean'):.4f} | {worst('log_D_max'):.2f} "
            f"| {mean('log_D_mean'):.3f} ({mean('log_D_abs_mean'):.1f}) | {worst('log_D_rel_max'):.1e} |"
        )
    return "\n".join(pairs) + "\n\n" + "\n".join(lines)


# --------------------------------------------------------------------------------------------------
# Part "scaling": time per call from 1k to 10M archive states (issue 14).
# --------------------------------------------------------------------------------------------------

SCALING_ARCHIVE_SIZES = (1_000, 10_000, 100_000, 1_000_000, 10_000_000)
SCALING_DIMS = (8, 72)
SCALING_BATCH = 4000  # the tuned examples' train batch: the states scored per archive per iteration
EPISODE_STEPS = 100


def walk_archive(num_states: int, dim: int, seed: int, stack: int = 4) -> torch.Tensor:
    """``num_states`` stacked states of smooth random walks in [-1, 1]^(dim / stack), float32, made in chunks
    (a stand-in for a long run's archive: consecutive stacked frames, trajectories of 100 steps)."""
    base = dim // stack
    generator = torch.Generator().manual_seed(seed)
    episodes = -(-num_states // EPISODE_STEPS)
    chunks = []
    for start in range(0, episodes, 10_000):
        count = min(10_000, episodes - start)
        origin = torch.rand(count, 1, base, generator=generator) * 2 - 1
        velocity = torch.randn(count, 1, base, generator=generator) * 0.03
        noise = torch.randn(count, EPISODE_STEPS + stack, base, generator=generator).mul_(0.01).cumsum_(1)
        steps = torch.arange(EPISODE_STEPS + stack, dtype=torch.float32)[None, :, None]
        positions = (origin + velocity * steps + noise).clamp_(-1, 1)
        chunks.append(torch.cat([positions[:, k : k + EPISODE_STEPS] for k in range(stack)], dim=2).reshape(-1, dim))
    return torch.cat(chunks)[:num_states]


def scaling(device: torch.device, sizes, dims, coreset_sizes, exact_max: int, rounds: int) -> list[dict]:
    rows = []
    for d in dims:
        sigma2 = D.rbf_sigma2(d)
        states = walk_archive(SCALING_BATCH, d, seed=1).to(device)
        last_exact = None
        for m in sizes:
            archive = walk_archive(m, d, seed=0).to(device)
            row = {"device": device.type, "d": d, "M": m, "N": SCALING_BATCH}
            if m <= exact_max:
                times = best_seconds(
                    {"exact": functools.partial(D.rbf_intrinsic_reward, states, archive, sigma2=sigma2, form="log")},
                    device,
                    rounds,
                )
                row["exact_s"], row["exact_how"] = times["exact"], "measured"
                last_exact = (m, times["exact"])
            elif last_exact is not None:
                row["exact_s"], row["exact_how"] = (
                    last_exact[1] * m / last_exact[0],
                    f"extrapolated from M={last_exact[0]}",
                )
            for size in coreset_sizes:
                start = time.perf_counter()
                coreset = D.build_rbf_coreset(archive, size=size)
                synchronize(device)
                row[f"build_{size}_s"] = time.perf_counter() - start
                row[f"cells_{size}"] = len(coreset)
                times = best_seconds(
                    {
                        "coreset": functools.partial(
                            D.rbf_coreset_intrinsic_reward, states, coreset, sigma2=sigma2, form="log"
                        )
                    },
                    device,
                    rounds,
                )
                row[f"coreset_{size}_s"] = times["coreset"]
            rows.append(row)
            print(f"scaling: d={d} M={m} done", file=sys.stderr, flush=True)
    return rows


def scaling_table(rows: list[dict], coreset_sizes) -> str:
    header = "| device | d | archive states M | exact reward ms (4000 states) |"
    for size in coreset_sizes:
        header += f" coreset C={size}: build s (once per archive) | reward ms | speedup over exact |"
    lines = [header, "|" + "---|" * (header.count("|") - 1)]
    for r in rows:
        exact = r.get("exact_s")
        exact_cell = (
            "-"
            if exact is None
            else f"{1e3 * exact:,.1f}" + ("" if r["exact_how"] == "measured" else f" ({r['exact_how']})")
        )
        line = f"| {r['device']} | {r['d']} | {r['M']:,} | {exact_cell} |"
        for size in coreset_sizes:
            speedup = "-" if exact is None else f"{exact / r[f'coreset_{size}_s']:,.0f}x"
            line += f" {r[f'build_{size}_s']:.2f} | {1e3 * r[f'coreset_{size}_s']:.1f} | {speedup} |"
        lines.append(line)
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


def write_outputs(text: str, rows: list[dict], args) -> None:
    print(text)
    if args.markdown:
        args.markdown.write_text(text + "\n")
    if args.csv:
        with args.csv.open("w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=sorted({key for row in rows for key in row}))
            writer.writeheader()
            writer.writerows(rows)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--part",
        choices=("throughput", "accuracy", "scaling"),
        default="throughput",
        help="throughput: exact RBF / WD / references on a grid; accuracy: coreset and RFF against the exact "
        "kernel on real archives (--archives); scaling: time per call from 1k to 10M archive states",
    )
    parser.add_argument(
        "--device",
        choices=("auto", "cpu", "cuda"),
        default="auto",
        help="auto = CPU, plus CUDA when torch.cuda.is_available(); cuda without a GPU is an error",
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
    parser.add_argument(
        "--archives",
        type=Path,
        nargs="+",
        help="accuracy: archive files (.parquet); those in one folder are one run: each is scored against the others",
    )
    parser.add_argument("--coreset-sizes", type=int, nargs="+", help="accuracy / scaling: coreset sizes C")
    parser.add_argument("--rff-frequencies", type=int, nargs="+", default=list(RFF_FREQUENCIES), help="accuracy: F")
    parser.add_argument("--max-query-states", type=int, default=MAX_QUERY_STATES, help="accuracy: states per pair")
    parser.add_argument("--archive-sizes", type=int, nargs="+", default=list(SCALING_ARCHIVE_SIZES), help="scaling: M")
    parser.add_argument("--dims", type=int, nargs="+", default=list(SCALING_DIMS), help="scaling: feature dims d")
    parser.add_argument(
        "--exact-max",
        type=int,
        default=1_000_000,
        help="scaling: largest M timed with the exact kernel (then extrapolated)",
    )
    parser.add_argument("--csv", type=Path, help="write the results as CSV")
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
        parser.error("--device cuda: torch.cuda.is_available() is False on this machine; use --device cpu or auto.")
    else:
        devices = [args.device]

    start_load = os.getloadavg()[0]
    if args.part == "accuracy":
        if not args.archives:
            parser.error(
                "--part accuracy needs --archives: the .parquet files of a run (e.g. rllib-sipo train file "
                "benchmarks/archives_navigation.yaml, then RUN_DIR/archives/*.parquet)."
            )
        missing = [str(path) for path in args.archives if not path.is_file()]
        if missing:
            parser.error(f"--archives: {missing} do not exist; pass archive files written by rllib-sipo train.")
        sizes = args.coreset_sizes or list(CORESET_SIZES)
        rows = accuracy(args.archives, torch.device(devices[-1]), sizes, args.rff_frequencies, args.max_query_states)
        text = "\n\n".join(
            [
                f"Intrinsic-reward accuracy against the exact kernel ({machine_line(devices[-1:], 'float32', start_load)}).",
                "Absolute errors of the reward per state and of D_j = sum of an episode's rewards, over every "
                "(archive j, states of archive i != j) pair of each run, sigma^2 = 0.02 d, eps = 1e-8; "
                "reference: the exact kernel in float64; max = worst pair, mean = mean over pairs.",
                accuracy_tables(rows),
            ]
        )
        write_outputs(text, rows, args)
        return
    if args.part == "scaling":
        sizes = args.coreset_sizes or [1024, 4096]
        rows = []
        for device_name in devices:
            rows += scaling(
                torch.device(device_name), args.archive_sizes, args.dims, sizes, args.exact_max, args.rounds
            )
        text = "\n\n".join(
            [
                f"Intrinsic-reward time against the archive size ({machine_line(devices, 'float32', start_load)}).",
                f"log-form reward of {SCALING_BATCH} states against one archive of stacked random-walk states, float32, "
                f"fastest of >= {args.rounds} rounds; exact times above --exact-max {args.exact_max:,} are extrapolated "
                "linearly in M (the exact kernel is O(N M d)).",
                scaling_table(rows, sizes),
            ]
        )
        write_outputs(text, rows, args)
        return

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
        f"{', '.join(sorted({r['memory_how'] for r in rows}))}; model = logit block + input copies; "
        f"coreset = the reward from a {D.RBF_CORESET_SIZE}-cell coreset of the archive (built outside the timing).",
        results_table(rows),
    ]
    if args.tune:
        tune_rows = [row for device_name in devices for row in tune(device_name, args.dtype, args.rounds)]
        sections += [f"Chunk-size sweep at N, M, d = {TARGET} (RBF kernel only):", tune_table(tune_rows)]
    write_outputs("\n\n".join(sections), rows, args)


if __name__ == "__main__":
    main()
