"""``rllib-sipo calibrate RUN_DIR``: the calibration of a population's archives, as text.

The numbers come from :mod:`rllib_sipo.population.calibration`; this module only renders them
(beside the progress tables, which it uses, and which read the calibration's manifest keys).
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from rllib_sipo.archives import storage
from rllib_sipo.diversity.calibration import (
    DEFAULT_C1,
    DEFAULT_C2,
    EXCESS_C2,
    RULE_TEXT,
    alpha_from_balance,
    balance_ends,
    task_return_range,
)
from rllib_sipo.population import manifest as M
from rllib_sipo.population.calibration import (
    AGGREGATE_SETTING,
    CALIBRATION,
    CLOSE,
    DIFFERENT,
    SAME,
    MeasureSettings,
    balance_points,
    diversity_report,
    load_archive_episodes,
    trial_returns,
)
from rllib_sipo.population.experiment import build_sipo_config
from rllib_sipo.population.feature_scale import scaled
from rllib_sipo.population.progress import fmt, markdown_table


def run_directory_report(run_dir: str, *, c1: float = DEFAULT_C1, c2: Optional[float] = None) -> str:
    """``rllib-sipo calibrate RUN_DIR``: the D matrix, self-spreads, suggested delta/alpha and a verdict per pair.

    Works on any finished or partial population: every policy whose archive exists is included. The
    measure, reward form, features, normalization and aggregate are the population's own (its
    manifest's config); ``delta`` / ``alpha`` of that config are not used.
    """
    manifest = M.Manifest.load(run_dir)
    if manifest is None:
        raise FileNotFoundError(
            f"{run_dir} has no {M.MANIFEST_FILE}; pass a run directory printed by `rllib-sipo train`."
        )
    records = [r for r in manifest.data.get(M.POLICIES, []) if r.get(M.ARCHIVE_PATH)]
    paths = [storage.inside(run_dir, r[M.ARCHIVE_PATH], what=f"policy {r[M.POLICY]}'s archive_path") for r in records]
    paths = [p for p in paths if storage.exists(p)]
    if not paths:
        raise FileNotFoundError(f"{run_dir} holds no archive yet; calibration needs at least policy 1's archive.")
    # The population's recorded feature scale (policies 2..M trained with it), not the archives' extent.
    base = scaled(dict(manifest.data.get(M.CONFIG) or {}), manifest.data)
    chosen = manifest.data.get(CALIBRATION) or {}
    if AGGREGATE_SETTING in chosen:  # chosen from archive 1 after policy 1: what policies 2..M measured
        base[AGGREGATE_SETTING] = chosen[AGGREGATE_SETTING]
    config = build_sipo_config({**base, "delta": 1.0, "alpha": 1.0, "archives": []})
    report = diversity_report(config, paths, c1=c1)
    names = [f"archive {r[M.POLICY]}" for r in records[: len(paths)]]
    lines = [
        f"SIPO calibration: {run_dir}  ({len(paths)} archive(s); measure {report['measure']} form {report['form']}, "
        f"{report['aggregate']} D per episode, c1={c1})",
        "",
        "D of row i's episodes against archive j (what policy i's training would measure as D_j):",
        markdown_table(["", *names], [[names[i], *[fmt(v, 4) for v in row]] for i, row in enumerate(report["matrix"])]),
        "",
        "self-spread (each episode against the rest of its own archive) and the threshold it suggests:",
        markdown_table(
            ["archive", "episodes", "mean", "std", "min", "max", "delta"],
            [
                [names[i], s["episodes"], fmt(s["mean"], 4), fmt(s["std"], 3), fmt(s["min"], 4), fmt(s["max"], 4)]
                + [fmt(report["delta"][i], 4)]
                for i, s in enumerate(report["self_spread"])
            ],
        ),
        "",
        f"verdicts (D >= delta_j: {DIFFERENT}; D <= self-spread mean of j: {SAME}; between: {CLOSE}):",
    ]
    for pair, verdict_text in report["verdicts"].items():
        i, j = (int(x) for x in pair.split("-"))
        lines.append(f"  policy {i} vs archive {j}: {verdict_text} (D={fmt(report['matrix'][i - 1][j - 1], 4)})")
    suggestion = f"suggested: delta={fmt(report['delta'][0], 4)} (archive 1)"
    first = records[0]
    if first.get(M.TRIAL_PATH):
        try:
            returns = trial_returns(
                storage.inside(run_dir, first[M.TRIAL_PATH], what=f"policy {first[M.POLICY]}'s trial_path")
            )
            # As delta: auto balances it (rllib_sipo.population.calibration.auto_calibration).
            excess = config.diversity_aggregate == "excess"
            c2 = (EXCESS_C2 if excess else DEFAULT_C2) if c2 is None else c2
            settings = MeasureSettings.from_config(config)
            (episodes,) = load_archive_episodes(paths[:1], settings)
            lowest, farthest = balance_points(episodes, settings, int(config.state_stack))
            start, end = balance_ends(
                report["delta"][0],
                report["self_spread"][0]["mean"],
                settings.orientation,
                balance_level=lowest,
                balance_to=farthest,
            )
            alpha = alpha_from_balance(
                task_return_range(returns),
                end,
                config.multiplier_max,
                c2=c2,
                level=start,
                steps_per_episode=float(np.mean([len(e) for e in episodes])) if excess else 1.0,
            )
            suggestion += (
                f", alpha={fmt(alpha, 4)} (policy 1's return range, c2={c2}, multiplier_max={config.multiplier_max})"
            )
        except (FileNotFoundError, ValueError) as error:
            suggestion += f"; alpha: not suggested ({error})"
    lines += ["", suggestion, f"rule: {RULE_TEXT}"]
    recorded = manifest.data.get(CALIBRATION)
    if recorded:
        lines.append(
            f"this population was calibrated with: delta={fmt(recorded.get('delta'), 4)}, alpha={fmt(recorded.get('alpha'), 4)}"
        )
    return "\n".join(lines)
