"""Sweeps: one whole population per sample of a Tune search space.

A config holding Tune search spaces is resolved into samples (Tune's variant generator, so
``grid_search``, ``tune.choice`` & co. mean what they mean in Tune) and each sample trains a whole
population (:func:`rllib_sipo.population.driver.train_population`) in
``<sweep_dir>/sample_<k>_<desc>/``, one after another. ``sweep.json`` records the samples, so a
rerun resolves the same ones and resumes their populations; ``sweep.csv`` and ``sweep.md`` hold the
results table. With ``max_concurrent > 1`` the populations train at the same time, each in its own
Ray task (:mod:`rllib_sipo.population.parallel`).
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import functools
import io
import json
import re
import sys
from dataclasses import dataclass
from typing import Any, Dict, List, Mapping, Optional, Tuple

import numpy as np
from ray.tune.search.variant_generator import generate_variants

from rllib_sipo.algorithm.settings import SIPOSettings
from rllib_sipo.archives import storage
from rllib_sipo.archives.storage import jsonable
from rllib_sipo.population import manifest as M
from rllib_sipo.population import parallel, progress, resources
from rllib_sipo.population.driver import (
    PopulationConfigMismatch,
    PopulationError,
    PopulationInterrupted,
    PopulationResult,
    check_population,
    config_differences,
    ensure_ray,
    hold_run_directory,
    train_population,
)
from rllib_sipo.population.experiment import (
    CONFIG_ALPHA,
    CONFIG_DELTA,
    DEFAULT_MAX_CONCURRENT,
    DEFAULT_NUM_SAMPLES,
    NUM_SAMPLES,
    ExperimentSpecError,
    check_config_keys,
    config_to_dict,
)
from rllib_sipo.population.signals import StopSignals
from rllib_sipo.setting_names import SIPOSettingsError, renamed_settings

SWEEP_MANIFEST_FILE = "sweep.json"
SWEEP_TABLE_CSV = "sweep.csv"
SWEEP_TABLE_MD = "sweep.md"
SWEEP_KIND = "sipo_sweep"

# --- Keys of sweep.json (its "kind" key is the population manifest's ``KIND_KEY``; ``num_samples``
# the experiment spec's ``NUM_SAMPLES``). ----------------------------------------------------------
SEARCH_SPACE = "search_space"
SAMPLES = "samples"
SAMPLE_INDEX = "index"
SAMPLE_DIR = "dir"  # relative to the sweep directory: the sample's population run directory
SAMPLE_RESOLVED = "resolved"


@dataclass
class SweepSample:
    """One resolved sample of a search space."""

    index: int
    name: str
    resolved: Dict[str, Any]  # "path/to/key" -> value, for the swept keys only
    config: Dict[str, Any]


@dataclass
class SweepResult:
    sweep_dir: str
    samples: List[SweepSample]
    populations: List[Optional[PopulationResult]]
    errors: List[Optional[str]]
    headers: List[str]
    rows: List[List[str]]

    def table(self) -> str:
        return progress.sweep_table(self.headers, self.rows, self.sweep_dir)


def _short_value(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    return str(jsonable(value))


def _sample_name(index: int, resolved: Mapping[str, Any]) -> str:
    desc = ",".join(f"{key.rsplit('/', 1)[-1]}={_short_value(v)}" for key, v in resolved.items())
    desc = re.sub(r"[^A-Za-z0-9._=,-]+", "_", desc)[:80].strip("_")
    return f"sample_{index}_{desc}" if desc else f"sample_{index}"


def _flat_keys(config: Mapping[str, Any], prefix: str = "") -> List[str]:
    keys = []
    for key, value in config.items():
        path = f"{prefix}{key}"
        keys.append(path)
        if isinstance(value, Mapping):
            keys.extend(_flat_keys(value, prefix=f"{path}/"))
    return keys


def resolve_samples(
    config: Mapping[str, Any], num_samples: int = DEFAULT_NUM_SAMPLES, seed: int = 0
) -> List[SweepSample]:
    """Tune's variant generator over a config dict: ``grid_search`` expands, domains sample.

    Random domains (``tune.choice``, ``tune.uniform`` ...) are drawn with ``seed``, so rerunning the
    same sweep resolves the same samples and resumes their populations.
    """
    order = _flat_keys(config)
    random_state = np.random.RandomState(seed)
    samples: List[SweepSample] = []
    for _ in range(num_samples):
        for resolved_vars, variant in generate_variants(copy.deepcopy(dict(config)), random_state=random_state):
            paths = sorted(
                resolved_vars,
                key=lambda p: order.index("/".join(map(str, p))) if "/".join(map(str, p)) in order else len(order),
            )
            resolved = {"/".join(map(str, path)): resolved_vars[path] for path in paths}
            index = len(samples) + 1
            samples.append(SweepSample(index, _sample_name(index, resolved), resolved, variant))
    return samples


SWEEP_FIXED_COLUMNS = (CONFIG_DELTA, CONFIG_ALPHA)
#: Column of policy i's mean episode return over its archive's episodes (the final policy's rollouts).
ARCHIVE_RETURN_COLUMN = "archive_return_{}"
#: Column of policy i's training episode_return_mean at its last training iteration.
TRAIN_RETURN_COLUMN = "train_return_{}"


def _sweep_rows(samples, populations, errors, num_policies) -> Tuple[List[str], List[List[str]]]:
    swept = [k for k in dict.fromkeys(k for s in samples for k in s.resolved) if k not in SWEEP_FIXED_COLUMNS]
    policies = range(1, num_policies + 1)
    headers = [
        "sample",
        *SWEEP_FIXED_COLUMNS,
        *swept,
        *[column.format(i) for i in policies for column in (ARCHIVE_RETURN_COLUMN, TRAIN_RETURN_COLUMN)],
        "mean D_j",
        "min D_j",
        "constraints met",
        "status",
        "run dir",
    ]
    defaults = dataclasses.asdict(SIPOSettings())
    rows = []
    for sample, population, error in zip(samples, populations, errors):
        records = {r[M.POLICY]: r for r in (population.policies if population else [])}
        diversities = [v for r in records.values() for v in (r.get(M.DIVERSITY) or {}).values() if v is not None]
        satisfied = [
            v for r in records.values() for v in (r.get(M.CONSTRAINT_SATISFIED) or {}).values() if v is not None
        ]
        finished = sum(r.get(M.STATUS) == M.STATUS_FINISHED for r in records.values())
        status = f"error: {error[:60]}" if error else f"{finished}/{num_policies} finished"
        rows.append(
            [
                str(sample.index),
                *[_short_value(sample.config.get(key, defaults.get(key))) for key in SWEEP_FIXED_COLUMNS],
                *[_short_value(sample.resolved.get(key, "-")) for key in swept],
                *[
                    progress.fmt(records.get(i, {}).get(key))
                    for i in policies
                    for key in (M.ARCHIVE_RETURN_MEAN, M.FINAL_RETURN)
                ],
                progress.fmt(float(np.mean(diversities)) if diversities else None),
                progress.fmt(min(diversities) if diversities else None),
                f"{int(sum(satisfied))}/{len(satisfied)}" if satisfied else "-",
                status,
                sample.name,
            ]
        )
    return headers, rows


def _write_sweep_tables(sweep_dir: str, headers, rows) -> None:
    buffer = io.StringIO()
    writer = csv.writer(buffer)
    writer.writerow(headers)
    writer.writerows(rows)
    storage.write_text_atomic(storage.join(sweep_dir, SWEEP_TABLE_CSV), buffer.getvalue())
    storage.write_text_atomic(storage.join(sweep_dir, SWEEP_TABLE_MD), progress.markdown_table(headers, rows) + "\n")


def read_sweep_manifest(sweep_dir: str) -> Optional[Dict[str, Any]]:
    """The recorded ``sweep.json`` of ``sweep_dir`` (None if there is none), refused with
    ``ManifestError`` when it is not a JSON object and with ``storage.OutsideRunDirectory`` when a
    sample directory it names does not lie inside ``sweep_dir``."""
    path = storage.join(sweep_dir, SWEEP_MANIFEST_FILE)
    if not storage.exists(path):
        return None
    try:
        recorded = json.loads(storage.read_text(path))
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise M.ManifestError(
            f"The sweep manifest {path!r} is not valid JSON ({error}). It is written atomically, so it was edited "
            "by hand; restore it or use a new run directory."
        ) from None
    samples = recorded.get(SAMPLES) if isinstance(recorded, dict) else None
    if not isinstance(samples, list) or not all(isinstance(s, dict) for s in samples):
        raise M.ManifestError(
            f"The sweep manifest {path!r} has no list of sample objects under {SAMPLES!r}. It is written "
            "atomically, so it was edited by hand; restore it or use a new run directory."
        )
    for sample in samples:
        storage.inside(sweep_dir, sample.get(SAMPLE_DIR), what=f"{SWEEP_MANIFEST_FILE}'s {SAMPLE_DIR}")
    try:
        return _with_new_setting_names(recorded)
    except SIPOSettingsError as error:  # an old name beside its new one: the package never writes both
        raise M.ManifestError(f"The sweep manifest {path!r}: {error} It was edited by hand; restore it.") from None


def _with_new_setting_names(recorded: Dict[str, Any]) -> Dict[str, Any]:
    """A ``sweep.json`` written before the settings were renamed, read with the new names (silently: the
    package wrote it): in its search space and in each sample's swept keys (the top-level ones are setting names)."""

    def renamed(value):
        return renamed_settings(value, where=SWEEP_MANIFEST_FILE, warn=False) if isinstance(value, dict) else value

    samples = [{**sample, SAMPLE_RESOLVED: renamed(sample.get(SAMPLE_RESOLVED))} for sample in recorded[SAMPLES]]
    return {**recorded, SEARCH_SPACE: renamed(recorded.get(SEARCH_SPACE)), SAMPLES: samples}


def _keep_recorded_dirs(samples: List[SweepSample], recorded: Mapping[str, Any]) -> None:
    """Each sample trains in the directory ``sweep.json`` recorded for it (same index, same swept values):
    a sample whose swept key was renamed since (``lambda_lr`` -> ``multiplier_lr``) keeps its old directory name."""
    dirs = {
        (entry.get(SAMPLE_INDEX), json.dumps(entry.get(SAMPLE_RESOLVED), sort_keys=True)): entry.get(SAMPLE_DIR)
        for entry in recorded[SAMPLES]
    }
    for sample in samples:
        sample.name = dirs.get((sample.index, json.dumps(jsonable(sample.resolved), sort_keys=True)), sample.name)


def recorded_sample_dirs(sweep_dir: str) -> List[str]:
    """The sample directories ``sweep.json`` names (each checked to lie inside ``sweep_dir``)."""
    recorded = read_sweep_manifest(sweep_dir)
    if recorded is None:
        return []
    return [storage.join(sweep_dir, sample[SAMPLE_DIR]) for sample in recorded[SAMPLES]]


def _open_sweep_manifest(
    sweep_dir: str, search_space: Dict[str, Any], samples: List[SweepSample], num_samples: int
) -> None:
    path = storage.join(sweep_dir, SWEEP_MANIFEST_FILE)
    recorded = read_sweep_manifest(sweep_dir)
    if recorded is not None:
        _keep_recorded_dirs(samples, recorded)
    wanted = {
        M.KIND_KEY: SWEEP_KIND,
        SEARCH_SPACE: jsonable(search_space),
        NUM_SAMPLES: num_samples,
        SAMPLES: [{SAMPLE_INDEX: s.index, SAMPLE_DIR: s.name, SAMPLE_RESOLVED: jsonable(s.resolved)} for s in samples],
    }
    if recorded is not None:
        paths = config_differences({k: recorded.get(k) for k in wanted}, wanted)
        if paths:
            raise PopulationConfigMismatch(
                f"The sweep directory {sweep_dir} was made with another search space (differences at {paths}). "
                "Its populations are never overwritten. Fix: rerun with the recorded search space (sweep.json) or "
                "pass another --storage-path / experiment name."
            )
        return
    storage.makedirs(sweep_dir)
    storage.write_text_atomic(path, json.dumps(wanted, indent=2) + "\n")


def check_sweep(
    search_space: Mapping[str, Any],
    num_policies: int,
    stop: Mapping[str, Any],
    num_samples: int = 1,
    sample_seed: int = 0,
    **population_kwargs,
) -> List[SweepSample]:
    """The sweep's samples, each checked as :func:`~rllib_sipo.population.driver.check_population` does
    (before Ray starts, writing nothing); raises ``ExperimentSpecError`` naming the sample."""
    check_config_keys(search_space)
    samples = resolve_samples(search_space, num_samples=num_samples, seed=sample_seed)
    for sample in samples:
        try:
            check_population(sample.config, num_policies, stop, **population_kwargs)
        except ExperimentSpecError as error:
            raise ExperimentSpecError(f"sweep sample {sample.name} ({sample.resolved}): {error}") from None
    return samples


def _load_population(sweep_dir: str, sample: SweepSample) -> Optional[PopulationResult]:
    """What a sample's run directory holds so far (None before its manifest was written)."""
    run_dir = storage.join(sweep_dir, sample.name)
    manifest = M.Manifest.load(run_dir)
    return PopulationResult(run_dir, manifest.data) if manifest else None


def _train_sample(
    sample: SweepSample, sweep_dir: str, num_policies: int, stop, progress_output: bool, population_kwargs
) -> Tuple[Optional[PopulationResult], Optional[str]]:
    """One sample's population: ``(result, None)``, or ``(what it holds, error)`` when it failed.

    Interruptions propagate: they stop the whole sweep. Runs in the caller's process
    (``max_concurrent=1``) or in a Ray task of :mod:`rllib_sipo.population.parallel`.
    """
    try:
        result = train_population(
            sample.config,
            num_policies,
            storage.join(sweep_dir, sample.name),
            stop,
            progress_output=progress_output,
            label=f"[{sample.name}] ",
            **population_kwargs,
        )
        return result, None
    except PopulationInterrupted:
        raise
    except (PopulationError, ExperimentSpecError) as error:
        return _load_population(sweep_dir, sample), str(error)


def _require_max_concurrent(max_concurrent: Any) -> None:
    if isinstance(max_concurrent, bool) or not isinstance(max_concurrent, int) or max_concurrent < 1:
        raise ExperimentSpecError(
            f"max_concurrent={max_concurrent!r} is invalid: it must be an integer >= 1 (how many of the sweep's "
            "populations train at once). Fix: e.g. max_concurrent=4 (CLI: --max-concurrent 4; YAML: "
            "sipo: {max_concurrent: 4})."
        )


def train_sweep(
    config,
    num_policies: int,
    storage_path: str,
    stop: Mapping[str, Any],
    *,
    num_samples: int = DEFAULT_NUM_SAMPLES,
    sample_seed: int = 0,
    max_concurrent: int = DEFAULT_MAX_CONCURRENT,
    progress_output: bool = True,
    **population_kwargs,
) -> SweepResult:
    """Trains one population per sample of the config's Tune search spaces, ``max_concurrent`` at a time.

    ``config`` is a SIPOConfig or dict whose values may be ``tune.grid_search([...])`` (in YAML:
    ``{grid_search: [...]}``), ``tune.choice([...])`` and the other Tune domains, e.g.
    ``{"delta": tune.grid_search([0.5, 1.0]), "alpha": tune.grid_search([0.5, 1.0])}``. Sample ``k``
    trains in ``<storage_path>/sample_<k>_<desc>/`` with :func:`train_population` (so each sample
    resumes on its own). ``max_concurrent=1`` trains the samples one after another in this process;
    ``k > 1`` trains up to ``k`` populations at once, each in its own Ray task
    (:mod:`rllib_sipo.population.parallel`; ``callbacks`` must then be picklable), after checking that
    the cluster holds ``k`` trials at once. A failed sample is reported in the table and the sweep goes
    on; an interruption stops the sweep (every running population saves its state; rerun to resume). The table (one row per sample: delta, alpha, swept keys, per
    policy ``i`` its archive return ``archive_return_i`` and its final training return
    ``train_return_i``, D_j summary) is printed and written to ``sweep.csv`` and ``sweep.md``.
    """
    search_space = config_to_dict(config)
    check_config_keys(search_space)
    _require_max_concurrent(max_concurrent)
    samples = check_sweep(search_space, num_policies, stop, num_samples, sample_seed, **population_kwargs)
    sweep_dir = storage.normalize(storage_path)
    lock = hold_run_directory(sweep_dir, "a sweep driver")
    try:
        with StopSignals():
            return _train_samples(
                search_space,
                samples,
                num_samples,
                sweep_dir,
                num_policies,
                stop,
                progress_output,
                max_concurrent,
                population_kwargs,
            )
    finally:
        lock.release()


def _train_samples(
    search_space,
    samples,
    num_samples,
    sweep_dir,
    num_policies,
    stop,
    progress_output,
    max_concurrent,
    population_kwargs,
) -> SweepResult:
    ensure_ray()
    # Before sweep.json records the search space: a config that cannot be placed is fixed and rerun.
    resources.check_placement(
        [s.config for s in samples],
        concurrent=max_concurrent,
        what=f"{min(max_concurrent, len(samples))} trial(s) of this sweep at once (max_concurrent={max_concurrent})",
    )
    _open_sweep_manifest(sweep_dir, search_space, samples, num_samples)
    jobs = [
        functools.partial(_train_sample, sample, sweep_dir, num_policies, stop, progress_output, population_kwargs)
        for sample in samples
    ]
    outcomes: List[Tuple[Optional[PopulationResult], Optional[str]]] = [(None, None)] * len(samples)

    def start(index: int) -> None:
        if progress_output:
            sample = samples[index]
            print(f"=== {sample.name} ({sample.index}/{len(samples)}): {sample.resolved}", flush=True)

    def finish(index: int, outcome) -> None:
        sample = samples[index]
        if isinstance(outcome, parallel.JobLost):
            outcome = (_load_population(sweep_dir, sample), f"its population's driver task died: {outcome.message}")
        if outcome[1]:
            print(f"{sample.name} failed: {outcome[1]}", file=sys.stderr, flush=True)
        outcomes[index] = outcome

    if max_concurrent == 1:
        for index, job in enumerate(jobs):
            start(index)
            finish(index, job())
    else:
        parallel.run_concurrently(jobs, max_concurrent, on_start=start, on_result=finish)
    populations = [population for population, _ in outcomes]
    errors = [str(error).splitlines()[0] if error else None for _, error in outcomes]
    headers, rows = _sweep_rows(samples, populations, errors, num_policies)
    _write_sweep_tables(sweep_dir, headers, rows)
    result = SweepResult(sweep_dir, samples, populations, errors, headers, rows)
    if progress_output:
        print(result.table(), flush=True)
    return result
