"""What a population run shows on the terminal: one line per training result, tables at the end.

:class:`PopulationProgress` is a Tune callback (it runs on the driver, next to Tune's own loggers):
every training result of policy ``i`` of ``M`` prints the env steps against the stop criterion, the
current return and each multiplier ``lambda_j`` with its measured diversity ``D_j``. At the end,
:func:`population_table` renders the manifest as a one-screen summary and :func:`sweep_table`
renders one row per sweep sample.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any, Dict, List, Mapping, Optional, Sequence

from ray.air.constants import TRAINING_ITERATION
from ray.rllib.utils.metrics import ENV_RUNNER_RESULTS, EPISODE_RETURN_MEAN, NUM_ENV_STEPS_SAMPLED_LIFETIME
from ray.tune import Callback
from ray.tune.result import TIME_TOTAL_S

from rllib_sipo.algorithm import constants as C
from rllib_sipo.algorithm.settings import CONSTRAINED_MEASURES
from rllib_sipo.baselines.methods import METHODS, method_of
from rllib_sipo.population import manifest as M
from rllib_sipo.population.calibration import CALIBRATION, CALIBRATION_ARCHIVE, CALIBRATION_AUTO
from rllib_sipo.population.constraints import CONSTRAINT_KEY, ConstraintTracker, constraint_summary

# --- Tune/RLlib result keys the population layer reads (RLlib's own constants). -------------------
RETURN_KEY = (ENV_RUNNER_RESULTS, EPISODE_RETURN_MEAN)
ENV_STEPS_KEY = NUM_ENV_STEPS_SAMPLED_LIFETIME
TRAINING_ITERATION_KEY = TRAINING_ITERATION
TIME_TOTAL_KEY = TIME_TOTAL_S


def lookup(result: Mapping[str, Any], key) -> Any:
    """``result["a"]["b"]`` for the key ``"a/b"`` or ``("a", "b")``; None if absent."""
    parts = key.split("/") if isinstance(key, str) else list(key)
    value: Any = result
    for part in parts:
        if not isinstance(value, Mapping) or part not in value:
            return None
        value = value[part]
    return value


def as_float(value: Any) -> Optional[float]:
    """A finite float, or None (missing, NaN, non-numeric)."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        return None
    return number if math.isfinite(number) else None


def stop_reached(result: Mapping[str, Any], stop: Mapping[str, Any]) -> bool:
    """Tune's dict stopper: a trial stops once any ``result[key] >= value``."""
    for key, target in stop.items():
        value = as_float(lookup(result, key))
        if value is not None and value >= target:
            return True
    return False


def fmt(value: Any, digits: int = 3) -> str:
    """Short rendering of a number for tables: ``-`` when missing, integers as such."""
    number = as_float(value)
    if number is None:
        return "-"
    if number == int(number) and abs(number) < 1e12:
        return str(int(number))
    if abs(number) >= 100:
        return f"{number:.1f}"
    if abs(number) < 1e-3:
        return f"{number:.2e}"
    return f"{number:.{digits}g}"


def flatten_sipo(sipo: Mapping[str, Any], prefix: str = "") -> Dict[str, float]:
    """``result["sipo"]`` as flat ``{"lambda_1": x, ...}`` (``"<module>/lambda_1"`` when nested)."""
    flat: Dict[str, float] = {}
    for key, value in (sipo or {}).items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten_sipo(value, prefix=f"{name}/"))
        else:
            number = as_float(value)
            flat[name] = number
    return flat


def per_archive(flat: Mapping[str, Any], name: str) -> Dict[str, Optional[float]]:
    """``{"1": lambda_1, ...}`` (or ``{"<module>/1": ...}``) from a flattened ``result["sipo"]``; for a renamed
    name (:data:`~rllib_sipo.algorithm.constants.RENAMED_RESULT_NAMES`) the old name's values where the new
    one has none (results written before the rename)."""
    out: Dict[str, Optional[float]] = {}
    for head in filter(None, (C.RENAMED_RESULT_NAMES.get(name), name)):  # the new name last: it wins
        for key, value in flat.items():
            prefix, _, last = key.rpartition("/")
            if last.startswith(f"{head}_") and last[len(head) + 1 :].isdigit():
                out[f"{prefix}/{last[len(head) + 1 :]}" if prefix else last[len(head) + 1 :]] = value
    return dict(sorted(out.items(), key=lambda kv: _archive_sort_key(kv[0])))


def _archive_sort_key(key: str):
    prefix, _, index = key.rpartition("/")
    return prefix, int(index)


class PopulationProgress(Callback):
    """Prints one line per Tune result of policy ``i`` of ``M`` (pickled with the Tuner: plain data)."""

    def __init__(
        self,
        policy: int,
        num_policies: int,
        stop: Mapping[str, Any],
        label: str = "",
        *,
        delta: Optional[float] = None,
        lambda_max: Optional[float] = None,
        joint_members: int = 0,
        latents: int = 0,
    ):
        """``joint_members``: PBT's M (``pbt_members``): the trial trains policies 1..M jointly; ``latents``:
        SMERL's M (``smerl_latents``): the trial trains one policy whose M latents are policies 1..M."""
        self.joint_members = joint_members
        self.latents = latents
        self.policy = policy
        self.num_policies = num_policies
        self.stop = dict(stop)
        self.label = label
        self._started: Optional[float] = None
        #: Constraint diagnostics over the results seen (policies 2..M with a numeric delta).
        numeric = isinstance(delta, (int, float)) and not isinstance(delta, bool) and lambda_max is not None
        self.constraints = ConstraintTracker(delta, lambda_max) if numeric and policy >= 2 else None

    def _print(self, text: str) -> None:
        print(text, file=sys.stdout, flush=True)

    def on_trial_start(self, iteration, trials, trial, **info):
        self._started = time.time()
        archives = self.policy - 1
        what = (
            f"training all {self.joint_members} policies jointly (PBT: each against the other {self.joint_members - 1})"
            if self.joint_members
            else f"training all {self.latents} policies as the latents of one (SMERL)"
            if self.latents
            else f"training against {archives} archive(s)"
        )
        self._print(f"{self.label}[policy {self.policy}/{self.num_policies}] {what}; stop at {self._stop_text()}")

    def on_trial_restore(self, iteration, trials, trial, **info):
        self._print(f"{self.label}[policy {self.policy}/{self.num_policies}] resumed from its latest checkpoint")

    def on_trial_result(self, iteration, trials, trial, result, **info):
        self._print(self.line(result))

    def on_trial_error(self, iteration, trials, trial, **info):
        self._print(f"{self.label}[policy {self.policy}/{self.num_policies}] trial errored: see {trial.path}/error.txt")

    def _stop_text(self) -> str:
        return ", ".join(f"{k} >= {fmt(v)}" for k, v in self.stop.items())

    def line(self, result: Mapping[str, Any]) -> str:
        """``[policy 2/3] it 7 | num_env_steps_sampled_lifetime 1400/2000 (70%) | return 0.85 | ...``."""
        parts = [f"{self.label}[policy {self.policy}/{self.num_policies}] it {result.get(TRAINING_ITERATION_KEY, '?')}"]
        for key, target in self.stop.items():
            value = as_float(lookup(result, key))
            share = f" ({100 * value / target:.0f}%)" if value is not None and target else ""
            parts.append(f"{key.rsplit('/', 1)[-1]} {fmt(value)}/{fmt(target)}{share}")
        if ENV_STEPS_KEY not in self.stop:
            parts.append(f"env steps {fmt(lookup(result, ENV_STEPS_KEY))}")
        parts.append(f"return {fmt(lookup(result, RETURN_KEY))}")
        flat = flatten_sipo(result.get(C.RESULTS_KEY) or {})
        lambdas, diversities = per_archive(flat, C.LAMBDA), per_archive(flat, C.DIVERSITY)
        if lambdas and any("/" in key for key in lambdas):  # several modules: "member_1: lambda 10 9.2 D 1.3 2.4"
            for module in dict.fromkeys(key.rpartition("/")[0] for key in lambdas):
                keys = [key for key in lambdas if key.rpartition("/")[0] == module]
                values = " ".join(fmt(lambdas[key]) for key in keys)
                parts.append(f"{module}: lambda {values} D {' '.join(fmt(diversities.get(key)) for key in keys)}")
        elif lambdas:
            parts.append(" ".join(f"lambda_{j} {fmt(v)} D_{j} {fmt(diversities.get(j))}" for j, v in lambdas.items()))
        if self.constraints is not None:
            self.constraints.add(result)
            states = self.constraints.states()
            if states:
                parts.append(f"constraint {constraint_summary(states)}")
        elapsed = as_float(result.get(TIME_TOTAL_KEY))
        if elapsed is not None:
            parts.append(f"{elapsed:.0f}s")
        return " | ".join(parts)


def _render(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    widths = [max(len(str(h)), *(len(str(r[i])) for r in rows)) if rows else len(str(h)) for i, h in enumerate(headers)]
    line = "  ".join(str(h).ljust(w) for h, w in zip(headers, widths))
    rule = "  ".join("-" * w for w in widths)
    body = ["  ".join(str(c).ljust(w) for c, w in zip(r, widths)) for r in rows]
    return "\n".join([line, rule, *body])


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(map(str, headers)) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    lines += ["| " + " | ".join(map(str, r)) + " |" for r in rows]
    return "\n".join(lines)


def _joined(values: Mapping[str, Any]) -> str:
    return " ".join(fmt(v) for v in values.values()) if values else "-"


POPULATION_HEADERS = (
    "policy",
    "status",
    "seed",
    "restarts",
    "env steps",
    "wall s",
    "return",
    "archive return",
    "lambda_j (j=1..)",
    "D_j (j=1..)",
    "constraint",
    "final state",
    "archive",
)


def population_rows(manifest: Mapping[str, Any], relative_to: Optional[str] = None) -> List[List[str]]:
    rows = []
    for record in manifest.get(M.POLICIES, []):
        archive = record.get(M.ARCHIVE_PATH) or "-"
        if relative_to and archive.startswith(relative_to):
            archive = archive[len(relative_to) :].lstrip("/")
        features = record.get(M.FINAL_STATE_FEATURES_MEAN)
        rows.append(
            [
                str(record.get(M.POLICY)),
                str(record.get(M.STATUS)),
                str(record.get(M.SEED)),
                str(len(record.get(M.RESTARTS) or [])),
                fmt(M.policy_env_steps(record)),
                fmt(record.get(M.WALL_TIME_S)),
                fmt(record.get(M.FINAL_RETURN)),
                fmt(record.get(M.ARCHIVE_RETURN_MEAN)),
                _joined(record.get(M.LAMBDA) or {}),
                _joined(record.get(M.DIVERSITY) or {}),
                constraint_summary(record.get(CONSTRAINT_KEY) or {}),
                "(" + ", ".join(fmt(x, 2) for x in features) + ")" if features and len(features) <= 4 else "-",
                archive,
            ]
        )
    return rows


def population_table(manifest: Mapping[str, Any]) -> str:
    """The one-screen summary of a population run (one row per policy)."""
    run_dir = manifest.get(M.RUN_DIR, "")
    title = f"SIPO population: {run_dir}  ({len(manifest.get(M.POLICIES, []))}/{manifest.get(M.NUM_POLICIES)} policies)"
    if manifest.get(M.CONFIG):
        title += f"  method: {METHODS[method_of(manifest[M.CONFIG])].title}"
    legend = (
        "restarts: attempts abandoned for an infeasible constraint (sipo.restart_infeasible; seed and return are "
        "the final attempt's, env steps all attempts'); "
        "return: training episode_return_mean at the end; archive return: mean over the archive's episodes; "
        "lambda_j, D_j: final multiplier and diversity against archive j (D_j in delta's units: D_j >= delta is "
        "different enough from policy j, larger is more different); constraint j: active (lambda_j moved, even if "
        "it is back at 0), "
        "vacuous (D_j above delta, lambda_j 0 all along: plain PPO), infeasible (lambda_j at multiplier_max with "
        "D_j < delta for many steps); final state: mean last-state features."
    )
    lines = [title, _render(POPULATION_HEADERS, population_rows(manifest, relative_to=run_dir)), legend]
    calibration = manifest.get(CALIBRATION)
    if calibration:
        lines.append(calibration_text(calibration))
    verdict = population_verdict(manifest)
    if verdict:
        lines.append(verdict)
    return "\n".join(lines)


def population_verdict(manifest: Mapping[str, Any]) -> Optional[str]:
    """One line: how many finished policies differ from every policy before them by SIPO's own measure
    (their final ``D_j >= delta`` against every earlier archive; policy 1 is the first strategy), and which
    did not. None before two policies finished, or without a threshold (DIPG, DvD, SMERL)."""
    finished = [r for r in manifest.get(M.POLICIES, []) if r.get(M.STATUS) == M.STATUS_FINISHED]
    later = [r for r in finished if r.get(M.POLICY, 0) >= 2]
    measure = (later[0].get(M.CONFIG) or {}).get("diversity_measure", "rbf") if later else None
    if len(finished) < 2 or not later or measure not in CONSTRAINED_MEASURES:
        return None
    distinct, close = 1 if any(r.get(M.POLICY) == 1 for r in finished) else 0, []
    for record in later:
        met = record.get(M.CONSTRAINT_SATISFIED) or {}
        short = [j for j, value in sorted(met.items(), key=lambda item: int(item[0])) if not value or value < 0.5]
        if met and not short:
            distinct += 1
        else:
            close.append(f"policy {record[M.POLICY]} (D_j < delta against archive {', '.join(short) or '?'})")
    delta = (later[0].get(M.CONFIG) or {}).get("delta")
    text = (
        f"verdict: {distinct} of {len(finished)} finished policies are different strategies by SIPO's measure "
        f"(policy 1, and each later policy whose final D_j >= delta = {fmt(delta, 4)} against every earlier archive)"
    )
    if close:
        text += "; not different enough: " + ", ".join(close)
    return text + ". `rllib-sipo evaluate RUN_DIR` rolls them out and compares their states."


def calibration_text(calibration: Mapping[str, Any]) -> str:
    """The manifest's calibration (``delta`` / ``alpha`` "auto"): chosen values, inputs and rule, one line each."""
    spread = calibration.get("spread") or {}
    chosen = ", ".join(f"{name}={fmt(calibration.get(name), 4)}" for name in calibration.get(CALIBRATION_AUTO, []))
    inputs = (
        f"self-spread of {calibration.get(CALIBRATION_ARCHIVE)}: {spread.get('episodes')} episodes, "
        f"{calibration.get('aggregate')} {str(calibration.get('measure', '')).upper()} D mean {fmt(spread.get('mean'), 4)} "
        f"(std {fmt(spread.get('std'), 3)}), c1={calibration.get('c1')}"
    )
    if calibration.get("alpha") is not None:
        inputs += (
            f"; J_range={fmt(calibration.get('task_return'), 4)}, c2={calibration.get('c2')}, "
            f"multiplier_max={calibration.get('multiplier_max')}"
        )
    return f"calibrated after policy 1: {chosen}\n  inputs: {inputs}\n  rule: {calibration.get('rule')}"


def population_markdown(manifest: Mapping[str, Any]) -> str:
    run_dir = manifest.get(M.RUN_DIR, "")
    return markdown_table(POPULATION_HEADERS, population_rows(manifest, relative_to=run_dir)) + "\n"


def sweep_table(headers: Sequence[str], rows: Sequence[Sequence[str]], sweep_dir: str) -> str:
    """The end-of-sweep table (one row per sample)."""
    legend = (
        "archive_return_i: mean episode return over policy i's archive episodes (its final policy's rollouts); "
        "train_return_i: its training episode_return_mean at the end; D_j: final diversity against archive j."
    )
    return "\n".join([f"SIPO sweep: {sweep_dir}  ({len(rows)} samples)", _render(headers, rows), legend])
