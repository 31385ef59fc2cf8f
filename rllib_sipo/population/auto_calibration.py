"""What a population chooses once, after policy 1, and keeps for every later policy and every resume.

Two things are measured on policy 1 and then fixed in the manifest, so a resumed run trains policies
``2..M`` exactly as an uninterrupted one would:

* the feature scale (:mod:`rllib_sipo.population.feature_scale`): min-max bounds for the diversity
  features where the config gives none;
* the settings written ``"auto"`` (``delta``, ``alpha``; paper App. B.6), chosen by
  :func:`rllib_sipo.population.calibration.auto_calibration` from policy 1's archive and returns.

:func:`policy_base_config` is the other side: the base config of policy ``i >= 2`` with both filled in.
The calibration math is in :mod:`rllib_sipo.population.calibration`; this module is the driver's
bookkeeping around it (when, from which files, what is recorded and printed).
"""

from __future__ import annotations

from typing import Any, Dict, Optional

from rllib_sipo.archives.storage import jsonable
from rllib_sipo.population import calibration as CAL
from rllib_sipo.population import feature_scale as FS
from rllib_sipo.population import manifest as M
from rllib_sipo.population.errors import CalibrationFailed, PopulationError
from rllib_sipo.population.experiment import build_sipo_config
from rllib_sipo.population.population_plan import AUTO_ALPHA, AUTO_DELTA, PopulationPlan
from rllib_sipo.population.run_layout import RunLayout


def policy_base_config(plan: PopulationPlan, index: int, manifest: Optional[M.Manifest]) -> Dict[str, Any]:
    """The base config of policy ``index``: from policy 2 on, with the population's feature scale
    (chosen after policy 1) as ``feature_bounds`` and "auto" values replaced by the calibration."""
    if index < 2:
        return plan.base_config
    base = FS.scaled(plan.base_config, manifest.data if manifest is not None else {})
    if not plan.auto:
        return base
    calibration = manifest.data.get(CAL.CALIBRATION) if manifest is not None else None
    if not calibration:
        raise PopulationError(
            f"policy {index} needs the calibrated {plan.auto} (chosen after policy 1), but the manifest has none."
        )
    # A run directory calibrated before a setting was chosen from the archive keeps that setting's default.
    chosen = [name for name in plan.from_archive if name in calibration]
    return {**base, **{name: calibration[name] for name in [*plan.auto, *chosen]}}


def choose_after_first_policy(
    plan: PopulationPlan, manifest: M.Manifest, layout: RunLayout, show_progress: bool, label: str
) -> None:
    """After policy 1 (trained now or earlier): the feature scale, then the "auto" settings, each once."""
    _ensure_feature_scale(plan, manifest, layout, show_progress, label)
    _ensure_calibration(plan, manifest, layout, show_progress, label)


def _ensure_feature_scale(
    plan: PopulationPlan, manifest: M.Manifest, layout: RunLayout, show_progress: bool, label: str
) -> None:
    """After policy 1: choose the population's feature scale once and record it (fixed for resumes).

    Only where min-max normalization has no ``feature_bounds``, and not for a run directory whose
    policy 2 started before feature scales were recorded (it keeps the archives' bounds it had).
    """
    data = manifest.data
    if plan.settings.num_policies < 2 or data.get(FS.FEATURE_SCALE) or not FS.needs_feature_scale(plan.base_config):
        return
    if any(r.get(M.CONFIG) is not None for r in data.get(M.POLICIES, []) if r[M.POLICY] >= 2):
        return
    record = manifest.policy(1)
    scale = FS.population_feature_scale(
        plan.base_config, layout.path(record.get(M.TRIAL_PATH)), layout.path(record[M.ARCHIVE_PATH])
    )
    if scale is None:
        return
    data[FS.FEATURE_SCALE] = scale.to_dict()
    manifest.add_event(1, FS.EVENT_FEATURE_SCALE, scale.describe())
    if show_progress:
        print(f"{label}[feature scale] {scale.describe()}", flush=True)


def _ensure_calibration(
    plan: PopulationPlan, manifest: M.Manifest, layout: RunLayout, show_progress: bool, label: str
) -> None:
    """After policy 1: choose every "auto" setting once, record it in the manifest (fixed for resumes)."""
    auto = plan.auto
    if not auto or plan.settings.num_policies < 2 or manifest.data.get(CAL.CALIBRATION):
        return
    record = manifest.policy(1)
    archive = layout.path(record[M.ARCHIVE_PATH])
    scaled = FS.scaled(plan.base_config, manifest.data)
    endings = CAL.aggregate_for_endings(archive) if CAL.AGGREGATE_SETTING in plan.from_archive else None
    if endings is not None:  # D_j, and so delta, in the aggregate the later policies train with
        scaled[CAL.AGGREGATE_SETTING] = endings.aggregate
    probe = build_sipo_config(
        {**scaled, AUTO_DELTA: 1.0, AUTO_ALPHA: 1.0, "seed": plan.base_seed, "archives": [archive]}
    )
    returns = CAL.trial_returns(layout.path(record[M.TRIAL_PATH])) if AUTO_ALPHA in auto else None
    fixed_delta = None if AUTO_DELTA in auto else plan.base_config[AUTO_DELTA]
    try:
        calibration = CAL.auto_calibration(probe, archive, policy_returns=returns, delta=fixed_delta)
    except ValueError as error:
        raise CalibrationFailed(
            f"{', '.join(auto)} 'auto' cannot be chosen from policy 1 of {layout.run_dir}: {error} Policy 1 "
            "is kept; the later policies were not started. Fix: set the value(s) by hand and run the population "
            "in another run directory (--storage-path or experiment name): policy 1's recorded config says "
            "'auto', so this directory resumes only with 'auto'."
        ) from None
    chosen = calibration.to_dict()
    chosen.update({CAL.CALIBRATION_AUTO: list(auto), CAL.CALIBRATION_ARCHIVE: record[M.ARCHIVE_PATH]})
    text = f"{', '.join(auto)} auto: {calibration.describe()}. Rule: {calibration.rule}"
    if endings is not None:
        chosen[CAL.AGGREGATE_SETTING] = endings.aggregate
        text += f"; {endings.describe()}"
    manifest.data[CAL.CALIBRATION] = jsonable(chosen)
    manifest.add_event(1, CAL.EVENT_CALIBRATED, text)
    if show_progress:
        print(f"{label}[calibration] {text}", flush=True)
