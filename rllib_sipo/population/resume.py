"""Rerunning a population on its run directory: what may be resumed, and what must be refused.

Finished policies are immutable: later policies trained against their archives. So a rerun is
refused (:class:`~rllib_sipo.population.errors.PopulationConfigMismatch`, nothing changed) when its
settings would have made a finished policy differently (:func:`check_compatible`), and a finished
policy whose archive is missing or replaced stops the run (:class:`~rllib_sipo.population.errors.RunDirectoryDamaged`:
no rerun can fix it) rather than being re-collected silently (:func:`verify_finished`). What is read
here is read without unpickling anything, so a damaged run directory is reported, not executed.
"""

from __future__ import annotations

import json
import sys
from typing import Any, Dict, List, Mapping, Optional, Sequence

from rllib_sipo.algorithm.settings import ACTION_MEASURES
from rllib_sipo.archives import storage
from rllib_sipo.archives.format import ArchiveError
from rllib_sipo.archives.storage import jsonable
from rllib_sipo.population import experiment as X
from rllib_sipo.population import manifest as M
from rllib_sipo.population import restarts as R
from rllib_sipo.population.archive_collection import archive_summary
from rllib_sipo.population.auto_calibration import policy_base_config
from rllib_sipo.population.errors import PopulationConfigMismatch, PopulationError, RunDirectoryDamaged
from rllib_sipo.population.population_plan import PopulationPlan
from rllib_sipo.population.run_layout import RunLayout
from rllib_sipo.population.training_strategy import IterativeLearning, earlier_checkpoints


def config_differences(recorded: Any, wanted: Any, prefix: str = "") -> List[str]:
    """Dotted paths where two JSON values differ."""
    if isinstance(recorded, dict) and isinstance(wanted, dict):
        out = []
        for key in sorted(set(recorded) | set(wanted)):
            path = f"{prefix}.{key}" if prefix else key
            if key not in recorded or key not in wanted:
                out.append(path)
            else:
                out.extend(config_differences(recorded[key], wanted[key], path))
        return out
    return [] if recorded == wanted else [prefix or "<value>"]


def _describe(values: Mapping[str, Any], paths: Sequence[str]) -> str:
    def get(path):
        value: Any = values
        for part in path.split("."):
            if not isinstance(value, dict) or part not in value:
                return "<unset>"
            value = value[part]
        return value

    return ", ".join(f"{p}={get(p)!r}" for p in paths)


def check_compatible(manifest: M.Manifest, plan: PopulationPlan, strategy: IterativeLearning, run_dir: str) -> None:
    """Finished policies are immutable: refuse a rerun whose settings would have made them differently."""
    finished = manifest.finished_policies()
    if not finished:
        return
    problems = []
    for record in finished:
        index = record[M.POLICY]
        try:
            base = policy_base_config(plan, index, manifest)
        except PopulationError:
            problems.append(
                f"policy {index} was trained with {plan.auto} = "
                f"{[record.get(M.CONFIG, {}).get(name) for name in plan.auto]}, not 'auto'"
            )
            continue
        abandoned = record.get(M.RESTARTS) or []
        wanted = jsonable(
            strategy.attempt_config(base, "", index, earlier_checkpoints(manifest, index), len(abandoned))
        )
        paths = config_differences(record.get(M.CONFIG), wanted)
        if paths:
            problems.append(
                f"policy {index} config differs at {paths} (recorded: {_describe(record.get(M.CONFIG), paths)}; "
                f"now: {_describe(wanted, paths)})"
            )
        attempt_stop = jsonable(R.remaining_stop(plan.stop, abandoned))
        if record.get(M.STOP) != attempt_stop:
            problems.append(f"policy {index} stop was {record.get(M.STOP)}, now {attempt_stop}")
    recorded_archive = manifest.data.get(M.ARCHIVE_SETTINGS)
    if recorded_archive != plan.settings.archive_settings():
        paths = config_differences(recorded_archive, plan.settings.archive_settings())
        problems.append(f"archive settings differ at {paths} (recorded: {recorded_archive})")
    if problems:
        raise PopulationConfigMismatch(
            f"The run directory {run_dir} holds {len(finished)} finished policies made with other "
            "settings: " + "; ".join(problems) + ". Finished policies are never retrained or overwritten. "
            "Fix: rerun with the recorded settings (see population.json) to continue this population, or "
            "pass another --storage-path / experiment name for the new settings."
        )


def verify_finished(manifest: M.Manifest, layout: RunLayout, plan: PopulationPlan, record: Dict[str, Any]) -> None:
    """A finished policy is skipped only with its archive as recorded; a lost checkpoint is a warning, unless
    the policies after it score actions with it."""
    index = record[M.POLICY]
    path = layout.path(record.get(M.ARCHIVE_PATH))
    if not path or not storage.exists(path):
        raise RunDirectoryDamaged(
            f"Policy {index} is finished in {manifest.path}, but its archive {path!r} is missing. "
            "Later policies depend on it, so it is not re-collected silently. Fix: restore the file, or start "
            "the population in a new run directory."
        )
    try:
        summary = archive_summary(path)
    except ArchiveError as error:
        raise RunDirectoryDamaged(
            f"Policy {index} is finished in {manifest.path}, but its archive cannot be used, and the "
            f"policies after it train against it, so it is never re-collected silently. {error}"
        ) from None
    if summary[M.ARCHIVE_CHECKSUM] != record.get(M.ARCHIVE_CHECKSUM):
        raise RunDirectoryDamaged(
            f"Policy {index}'s archive {path} has checksum {summary[M.ARCHIVE_CHECKSUM][:12]}..., but the "
            f"manifest recorded {str(record.get(M.ARCHIVE_CHECKSUM))[:12]}...: it was replaced after policy "
            f"{index} finished. Fix: restore the original file, or start a new run directory."
        )
    problem = checkpoint_problem(layout.path(record.get(M.CHECKPOINT_PATH)))
    if problem:
        later = index < plan.settings.num_policies
        measure = plan.base_config.get(X.CONFIG_DIVERSITY_MEASURE)
        if later and measure in ACTION_MEASURES:
            raise RunDirectoryDamaged(
                f"Policy {index} is finished in {manifest.path}, but its final checkpoint {problem}, and "
                f"the policies after it score actions with it (diversity_measure="
                f"{measure!r}). Fix: restore the checkpoint directory, "
                "or start the population in a new run directory."
            )
        print(
            f"rllib-sipo: warning: policy {index} is finished in {manifest.path}, but its final checkpoint "
            f"{problem}. Its archive is intact, so the policies after it still train against it; only "
            f"`rllib-sipo evaluate` needs the checkpoint. Fix: restore the checkpoint directory, evaluate the "
            f"other policies with --policies, or retrain policy {index} in a new run directory.",
            file=sys.stderr,
            flush=True,
        )


def checkpoint_problem(path: Optional[str]) -> Optional[str]:
    """What keeps ``path`` from being a loadable RLlib checkpoint, read without unpickling anything
    (``rllib_checkpoint.json`` and the constructor file it names), or None."""
    if not path:
        return "is not recorded in the manifest (no checkpoint_path)"
    if not storage.exists(path):
        return f"{path} does not exist"
    metadata = storage.join(path, "rllib_checkpoint.json")
    try:
        names = json.loads(storage.read_text(metadata))
    except (FileNotFoundError, OSError):
        return f"{path} has no rllib_checkpoint.json (RLlib's checkpoint metadata)"
    except ValueError:
        return f"{path} has an rllib_checkpoint.json that is not valid JSON"
    ctor = names.get("class_and_ctor_args_file") if isinstance(names, dict) else None
    if not ctor or not storage.exists(storage.join(path, ctor)):
        return f"{path} lacks the file its rllib_checkpoint.json names ({ctor!r})"
    return None
