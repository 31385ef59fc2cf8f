"""The evaluation report of a population run: ``RUN_DIR/report/`` with markdown, JSON and PNG plots.

``rllib-sipo evaluate RUN_DIR [--episodes N]`` (and :func:`write_report` in Python) rolls out every
finished policy of the run (:mod:`rllib_sipo.evaluation.rollouts`) and writes into the report directory
(default ``RUN_DIR/report``):

====================================  ==============================================================
file                                  content
====================================  ==============================================================
``report.json``                       everything below as data (keys: the constants of this module)
``report.md``                         the same as tables, with the plots embedded
``trajectories.png``                  navigation envs: every episode drawn over the arena, landmarks
``visitation_heatmaps.png``           per policy: where its states are (paper Fig. 5 style)
``diversity_matrix.png``              pairwise state-based diversity matrices (all / final states)
``learning_curves.png``               per policy: return, every ``lambda_j``, every ``D_j`` vs ``delta``
====================================  ==============================================================

Per policy: mean/std episode return, success rate (see ``evaluation.SUCCESS_DEFINITION``), episode
length, and for navigation envs the landmark counts (which landmark its episodes end on, how often).
Population: the pairwise state EMD matrices (Sec. 4.2), ``det(K)`` (App. B.2, Eq. 9) with its
``sigma_hat``, and the number of distinct landmarks the policies mainly reach (Table 1's count).
Training: the manifest's final ``lambda_j``/``D_j`` and the learning curves from each trial's
Tune ``result.json``.

Only the report directory's own files (the six above) are written, and they are replaced on every
run (each one atomically; a plot the new report does not draw, e.g. with ``--no-plots``, is removed);
nothing else in the run directory is touched, so checkpoints, archives and the manifest stay
exactly as training left them. Other files in the report directory are left alone.
"""

from __future__ import annotations

import base64
import html
import json
import os
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

from rllib_sipo.archives import storage
from rllib_sipo.evaluation import rollouts as E
from rllib_sipo.population import manifest as M

REPORT_DIR = "report"
REPORT_JSON = "report.json"
REPORT_MD = "report.md"
TRAJECTORIES_PNG = "trajectories.png"
VISITATION_PNG = "visitation_heatmaps.png"
DIVERSITY_PNG = "diversity_matrix.png"
LEARNING_CURVES_PNG = "learning_curves.png"
PLOT_FILES = (TRAJECTORIES_PNG, VISITATION_PNG, DIVERSITY_PNG, LEARNING_CURVES_PNG)
FORMAT_VERSION = 1
KIND = "sipo_evaluation"

# --- Top-level keys of report.json. ---------------------------------------------------------------
FORMAT_VERSION_KEY = "format_version"
KIND_KEY = "kind"
RUN_DIR = "run_dir"
CREATED = "created"
SETTINGS = "settings"
ENV = "env"
POLICIES = "policies"
DIVERSITY = "diversity"
POPULATION_DIVERSITY = "population_diversity"
LANDMARKS = "landmarks"
LEARNING_CURVES = "learning_curves"
PLOTS = "plots"
NOTES = "notes"

# --- settings keys. -------------------------------------------------------------------------------
EPISODES = "episodes"
EXPLORE = "explore"
SEED = "seed"
SIGMA_HAT = "sigma_hat"
MAX_STATES = "max_states"
DIVERSITY_FEATURES = "diversity_features"
FEATURE_SCALE = "feature_scale"
DELTA = "delta"
SUCCESS_DEFINITION = "success_definition"

# --- per-policy keys. -----------------------------------------------------------------------------
POLICY = "policy"
CHECKPOINT_PATH = "checkpoint_path"
RETURN_MEAN = "return_mean"
RETURN_STD = "return_std"
RETURNS = "returns"
SUCCESS_RATE = "success_rate"
LENGTH_MEAN = "episode_length_mean"
LENGTH_STD = "episode_length_std"
LENGTHS = "episode_lengths"
LANDMARK_COUNTS = "landmark_counts"
MAIN_LANDMARK = "main_landmark"
FINAL_STATE_MEAN = "final_state_mean"
TRAINING = "training"

# --- diversity keys. ------------------------------------------------------------------------------
MATRIX_POLICIES = "policies"
ALL_STATES = "all_states"
FINAL_STATES = "final_states"
MATRIX = "matrix"
DESCRIPTION = "description"
DET_K = "det_K"
KERNEL_MATRIX = "kernel_matrix"
EPISODE_PAIRS = "episode_pairs"
DISTINCT_MAIN_LANDMARKS = "distinct_main_landmarks"
NUM_LANDMARKS = "num_landmarks"

# --- learning-curve keys. -------------------------------------------------------------------------
ENV_STEPS = "env_steps"
RETURN = "return"
LAMBDA = "lambda"
D = "D"

ALL_STATES_DESCRIPTION = (
    "mean transport distance (state_emd / n) between the policies' reached states, each pooled over the "
    "evaluation episodes (uniformly subsampled to max_states states where larger), n = min(n_i, n_j): the 1-Wasserstein "
    "distance of the two state distributions, in feature units"
)
FINAL_STATES_DESCRIPTION = "the same on the episodes' final states only (one per episode): where the policies end up"
DET_K_DESCRIPTION = (
    "det(K), K_ij = mean over episode pairs k and timesteps h of exp(-||s_h^i - s_h^j||^2 / (2 sigma_hat^2)) "
    "(paper App. B.2, Eq. 9; trajectories truncated to the shorter one): 1 when all policies are far apart, "
    "0 when two coincide"
)


@dataclass
class EvaluationReport:
    """What :func:`write_report` returns: the report dict and where its files are."""

    report: Dict[str, Any]
    report_dir: str
    files: Dict[str, str]  # name -> full path

    @property
    def markdown_path(self) -> str:
        return self.files[REPORT_MD]

    @property
    def json_path(self) -> str:
        return self.files[REPORT_JSON]

    def _repr_html_(self) -> str:
        """Jupyter shows the summary table and every plot (PNG embedded), e.g. in the quickstart notebook."""
        parts = [
            f"<p><b>SIPO evaluation report</b>: <code>{html.escape(self.report_dir)}</code></p>",
            f"<pre>{html.escape(summary_text(self.report))}</pre>",
        ]
        for name, file in self.report[PLOTS].items():
            with open(self.files[file], "rb") as handle:
                data = base64.b64encode(handle.read()).decode()
            parts.append(
                f"<p><b>{html.escape(name.replace('_', ' '))}</b></p>"
                f'<img src="data:image/png;base64,{data}" style="max-width: 100%"/>'
            )
        return "\n".join(parts)


def _floats(values) -> List[float]:
    return [float(v) for v in np.asarray(values, dtype=float).ravel()]


def _matrix(matrix: np.ndarray) -> List[List[float]]:
    return [[float(v) for v in row] for row in np.asarray(matrix, dtype=float)]


def policy_entry(rollouts: E.PolicyRollouts) -> Dict[str, Any]:
    """The report's entry of one policy (see the module docstring)."""
    record = rollouts.record
    counts = rollouts.landmark_counts()
    return {
        POLICY: rollouts.policy,
        CHECKPOINT_PATH: rollouts.checkpoint_path,
        EPISODES: rollouts.num_episodes,
        RETURN_MEAN: float(np.mean(rollouts.returns)),
        RETURN_STD: float(np.std(rollouts.returns)),
        SUCCESS_RATE: float(np.mean(rollouts.terminated)),
        LENGTH_MEAN: float(np.mean(rollouts.lengths)),
        LENGTH_STD: float(np.std(rollouts.lengths)),
        RETURNS: _floats(rollouts.returns),
        LENGTHS: [int(v) for v in rollouts.lengths],
        LANDMARK_COUNTS: counts,
        MAIN_LANDMARK: E.main_landmark(rollouts) if counts is not None else None,
        FINAL_STATE_MEAN: _floats(rollouts.final_states().mean(axis=0)),
        TRAINING: {
            M.ENV_STEPS: record.get(M.ENV_STEPS),
            M.FINAL_RETURN: record.get(M.FINAL_RETURN),
            M.LAMBDA: record.get(M.LAMBDA) or {},
            M.DIVERSITY: record.get(M.DIVERSITY) or {},
            M.CONSTRAINT_SATISFIED: record.get(M.CONSTRAINT_SATISFIED) or {},
        },
    }


def build_report(
    evaluation: E.PopulationEvaluation,
    curves: Sequence[E.LearningCurve],
    *,
    sigma_hat: float = E.DEFAULT_SIGMA_HAT,
    max_states: Optional[int] = E.DEFAULT_MAX_STATES,
) -> Dict[str, Any]:
    """The report dict (JSON-ready) of an evaluation and the run's learning curves."""
    from rllib_sipo.archives.storage import jsonable

    rollouts = evaluation.rollouts
    policies = evaluation.policies
    notes = list(evaluation.skipped)
    # The states in the units policies 2..M trained in (the plots keep the env's own coordinates).
    scale = E.evaluation_scale(evaluation.manifest)
    dim = rollouts[0].features[0].shape[-1] if rollouts and rollouts[0].features else 0
    if scale is not None and not scale.fits(dim):
        notes.append(f"The feature scale has {len(scale.low)} dims and the features {dim}: measured unscaled.")
        scale = None

    def scaled(states: np.ndarray) -> np.ndarray:
        return states if scale is None else scale.apply(states)

    seed = evaluation.seed
    all_states = E.mean_emd_matrix([scaled(r.reached_states()) for r in rollouts], max_states=max_states, seed=seed)
    final_states = E.mean_emd_matrix([scaled(r.final_states()) for r in rollouts], max_states=max_states, seed=seed)
    kernel = E.population_kernel(rollouts, sigma_hat=sigma_hat, scale=scale)
    delta = (evaluation.manifest.get(M.CONFIG) or {}).get(DELTA)
    layout = evaluation.layout
    if (
        not evaluation.explore
        and all(all(np.array_equal(r.features[0], f) for f in r.features[1:]) for r in rollouts)
        and evaluation.episodes > 1
    ):
        notes.append(
            "Greedy actions in a deterministic env: every policy repeated the same episode. Pass --explore "
            "to see the spread of the stochastic policies (what the archives hold)."
        )
    if layout.randomized_layout:
        notes.append(
            "The env redraws its landmarks every episode (randomize_layout_each_episode): the landmarks "
            "drawn are the env's initial layout only."
        )
    if delta is not None:
        notes.append(
            f"D_j and delta = {delta:g} are in the training diversity measure's units (the intrinsic reward "
            "of the config); the state EMD matrices are an evaluation measure, in feature units."
        )
    if scale is not None:
        notes.append(f"The state EMD matrices and det(K) compare the diversity features {scale.describe()}.")
    report = {
        FORMAT_VERSION_KEY: FORMAT_VERSION,
        KIND_KEY: KIND,
        RUN_DIR: evaluation.run_dir,
        CREATED: M.now(),
        SETTINGS: {
            EPISODES: evaluation.episodes,
            EXPLORE: evaluation.explore,
            SEED: evaluation.seed,
            SIGMA_HAT: sigma_hat,
            MAX_STATES: max_states,
            DIVERSITY_FEATURES: evaluation.feature_spec,
            FEATURE_SCALE: None if scale is None else {"low": list(scale.low), "high": list(scale.high)},
            DELTA: delta,
            SUCCESS_DEFINITION: E.SUCCESS_DEFINITION,
        },
        ENV: jsonable(layout.to_dict()),
        POLICIES: [policy_entry(r) for r in rollouts],
        DIVERSITY: {
            MATRIX_POLICIES: policies,
            ALL_STATES: {MATRIX: _matrix(all_states), DESCRIPTION: ALL_STATES_DESCRIPTION},
            FINAL_STATES: {MATRIX: _matrix(final_states), DESCRIPTION: FINAL_STATES_DESCRIPTION},
        },
        POPULATION_DIVERSITY: {
            DET_K: float(np.linalg.det(kernel)),
            SIGMA_HAT: sigma_hat,
            KERNEL_MATRIX: _matrix(kernel),
            EPISODE_PAIRS: min(r.num_episodes for r in rollouts),
            DESCRIPTION: DET_K_DESCRIPTION,
        },
        LANDMARKS: None
        if rollouts[0].landmarks is None
        else {
            NUM_LANDMARKS: len(layout.landmark_positions or []),
            DISTINCT_MAIN_LANDMARKS: E.distinct_main_landmarks(rollouts),
        },
        LEARNING_CURVES: {
            str(c.policy): {
                ENV_STEPS: c.env_steps,
                RETURN: c.returns,
                LAMBDA: c.lambdas,
                D: c.diversities,
                DELTA: c.delta,
            }
            for c in curves
        },
        PLOTS: {},
        NOTES: notes,
    }
    return report


# --------------------------------------------------------------------------------------------------
# Markdown.
# --------------------------------------------------------------------------------------------------


def _fmt(value: Any, digits: int = 3) -> str:
    from rllib_sipo.population.progress import fmt

    return fmt(value, digits)


def _table(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    from rllib_sipo.population.progress import markdown_table

    return markdown_table(list(headers), [list(r) for r in rows])


def _counts_text(counts: Optional[Dict[str, int]]) -> str:
    if not counts:
        return "-"
    return ", ".join(f"{E.landmark_label_text(k)}: {v}" for k, v in counts.items())


def _per_archive_text(values: Dict[str, Any], symbol: str) -> str:
    return " ".join(f"{symbol}_{k}={_fmt(v)}" for k, v in values.items()) or "-"


def render_markdown(report: Dict[str, Any]) -> str:
    """``report.md``: settings, per-policy table, diversity matrices, population diversity, plots, notes."""
    settings = report[SETTINGS]
    env = report[ENV]
    mode = "sampled (--explore)" if settings[EXPLORE] else "greedy (deterministic)"
    lines = [
        f"# SIPO population evaluation: {os.path.basename(report[RUN_DIR].rstrip('/'))}",
        "",
        f"Run directory `{report[RUN_DIR]}`, env `{env['env_id']}` {json.dumps(env['env_config'])}; "
        f"{settings[EPISODES]} episodes per policy, {mode} actions, seed {settings[SEED]}; states compared: "
        f"diversity features {json.dumps(settings[DIVERSITY_FEATURES])}. Written {report[CREATED]}.",
        "",
        "## Policies",
        "",
    ]
    landmarks = report[LANDMARKS] is not None
    headers = ["policy", "episodes", "return (mean ± std)", "success rate", "episode length"]
    headers += ["landmarks reached"] if landmarks else []
    headers += ["train return", "λ_j (final)", "D_j (final)"]
    rows = []
    for entry in report[POLICIES]:
        row = [
            f"π{entry[POLICY]}",
            str(entry[EPISODES]),
            f"{_fmt(entry[RETURN_MEAN])} ± {_fmt(entry[RETURN_STD])}",
            _fmt(entry[SUCCESS_RATE]),
            f"{_fmt(entry[LENGTH_MEAN])} ± {_fmt(entry[LENGTH_STD])}",
        ]
        if landmarks:
            row.append(_counts_text(entry[LANDMARK_COUNTS]))
        training = entry[TRAINING]
        row += [
            _fmt(training.get(M.FINAL_RETURN)),
            _per_archive_text(training.get(M.LAMBDA) or {}, "λ"),
            _per_archive_text(training.get(M.DIVERSITY) or {}, "D"),
        ]
        rows.append(row)
    lines += [
        _table(headers, rows),
        "",
        f"Success: {settings[SUCCESS_DEFINITION]}. "
        f"Training columns: the manifest's last training result (δ = {_fmt(settings[DELTA])}; "
        "the constraint is D_j ≥ δ).",
        "",
    ]
    if landmarks:
        info = report[LANDMARKS]
        what = (
            "landmark assignment(s) (one landmark per agent)"
            if env["kind"] == E.ENV_COOPERATIVE_LANDMARKS
            else f"landmark(s) of {info[NUM_LANDMARKS]} (paper Table 1 counts these)"
        )
        lines += [
            f"**Landmarks discovered:** the policies mainly reach {info[DISTINCT_MAIN_LANDMARKS]} distinct {what}.",
            "",
        ]
    diversity = report[DIVERSITY]
    labels = [f"π{p}" for p in diversity[MATRIX_POLICIES]]
    lines += ["## Pairwise state-based diversity", ""]
    for key, title in ((ALL_STATES, "All reached states"), (FINAL_STATES, "Final states")):
        block = diversity[key]
        lines += [
            f"**{title}**: {block[DESCRIPTION]} (max_states = {settings[MAX_STATES]}).",
            "",
            _table(["", *labels], [[labels[i], *[_fmt(v) for v in row]] for i, row in enumerate(block[MATRIX])]),
            "",
        ]
    population = report[POPULATION_DIVERSITY]
    lines += [
        "## Population diversity",
        "",
        f"**det(K) = {_fmt(population[DET_K], 4)}** with σ̂ = {population[SIGMA_HAT]:g} over "
        f"{population[EPISODE_PAIRS]} episode pair(s): {population[DESCRIPTION]}.",
        "",
        _table(
            ["K", *labels], [[labels[i], *[_fmt(v) for v in row]] for i, row in enumerate(population[KERNEL_MATRIX])]
        ),
        "",
    ]
    if report[PLOTS]:
        lines += ["## Plots", ""]
        for name, file in report[PLOTS].items():
            lines += [f"**{name.replace('_', ' ')}**", "", f"![{name}]({file})", ""]
    if report[NOTES]:
        lines += ["## Notes", "", *[f"- {note}" for note in report[NOTES]], ""]
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------------
# Writing the report directory.
# --------------------------------------------------------------------------------------------------


def _save_png(fig, path: str) -> None:
    from rllib_sipo.evaluation import plots

    storage.write_bytes_atomic(path, plots.png_bytes(fig))


def write_plots(
    evaluation: E.PopulationEvaluation, curves, report: Dict[str, Any], report_dir: str, *, bins: int = 40
) -> Dict[str, str]:
    """Draws every plot that applies to the env into ``report_dir``; returns ``{name: file name}``."""
    from rllib_sipo.evaluation import plots

    written: Dict[str, str] = {}
    layout = evaluation.layout
    has_positions = all(r.positions for r in evaluation.rollouts)
    if has_positions and layout.kind in (E.ENV_NAVIGATION, E.ENV_COOPERATIVE_LANDMARKS):
        _save_png(plots.plot_trajectories(evaluation), storage.join(report_dir, TRAJECTORIES_PNG))
        written["trajectories"] = TRAJECTORIES_PNG
    if all(plots.visitation_points(r) is not None for r in evaluation.rollouts):
        _save_png(plots.plot_visitation_heatmaps(evaluation, bins=bins), storage.join(report_dir, VISITATION_PNG))
        written["visitation_heatmaps"] = VISITATION_PNG
    diversity = report[DIVERSITY]
    mode = "sampled" if evaluation.explore else "greedy"
    matrices = {
        f"state EMD, all reached states\n(mean transport distance, ≤{report[SETTINGS][MAX_STATES]} states each)": np.asarray(
            diversity[ALL_STATES][MATRIX]
        ),
        "state EMD, final states\n(mean transport distance)": np.asarray(diversity[FINAL_STATES][MATRIX]),
    }
    population = report[POPULATION_DIVERSITY]
    _save_png(
        plots.plot_diversity_matrix(
            matrices,
            evaluation.policies,
            suptitle=f"Pairwise state-based diversity, {evaluation.episodes} {mode} episodes per policy; "
            f"det(K) = {population[DET_K]:.3f} (σ̂ = {population[SIGMA_HAT]:g})",
        ),
        storage.join(report_dir, DIVERSITY_PNG),
    )
    written["diversity_matrix"] = DIVERSITY_PNG
    if curves:
        _save_png(
            plots.plot_learning_curves(curves, delta=report[SETTINGS][DELTA]),
            storage.join(report_dir, LEARNING_CURVES_PNG),
        )
        written["learning_curves"] = LEARNING_CURVES_PNG
    return written


def write_report(
    run_dir: str,
    *,
    episodes: int = E.DEFAULT_EPISODES,
    explore: bool = False,
    policies: Optional[Sequence[int]] = None,
    sigma_hat: float = E.DEFAULT_SIGMA_HAT,
    max_states: Optional[int] = E.DEFAULT_MAX_STATES,
    seed: int = E.DEFAULT_SEED,
    report_dir: Optional[str] = None,
    plots: bool = True,
    bins: int = 40,
) -> EvaluationReport:
    """Evaluates every finished policy of ``run_dir`` and writes the report (module docstring).

    ``report_dir`` defaults to ``RUN_DIR/report``; only its report files are replaced.
    """
    if (
        isinstance(sigma_hat, bool)
        or not isinstance(sigma_hat, (int, float))
        or not np.isfinite(sigma_hat)
        or sigma_hat <= 0
    ):
        raise E.EvaluationError(
            f"sigma_hat={sigma_hat!r} is invalid: it must be a finite number > 0. "
            f"Fix: pass e.g. --sigma-hat {E.DEFAULT_SIGMA_HAT}."
        )
    sigma_hat = float(sigma_hat)
    if isinstance(bins, bool) or not isinstance(bins, int) or bins < 2:
        raise E.EvaluationError(f"bins={bins!r} is invalid: it must be an int >= 2. Fix: pass e.g. --bins 40.")
    run_dir = storage.normalize(run_dir)
    evaluation = E.evaluate_population(run_dir, episodes=episodes, explore=explore, policies=policies, seed=seed)
    curves = E.read_learning_curves(run_dir, evaluation.manifest)
    if policies:
        curves = [c for c in curves if c.policy in set(policies)]
    report = build_report(evaluation, curves, sigma_hat=sigma_hat, max_states=max_states)
    report_dir = storage.normalize(report_dir) if report_dir else storage.join(run_dir, REPORT_DIR)
    storage.makedirs(report_dir)
    if plots:
        report[PLOTS] = write_plots(evaluation, curves, report, report_dir, bins=bins)
    for stale in set(PLOT_FILES) - set(report[PLOTS].values()):
        # A plot of an earlier report that this one did not draw (--no-plots, fewer policies, ...):
        # one of the report directory's own files, removed so the directory shows one report.
        if storage.exists(storage.join(report_dir, stale)):
            filesystem, inner = storage.filesystem_and_path(storage.join(report_dir, stale))
            filesystem.delete_file(inner)
    files = {name: storage.join(report_dir, name) for name in report[PLOTS].values()}
    files[REPORT_JSON] = storage.join(report_dir, REPORT_JSON)
    files[REPORT_MD] = storage.join(report_dir, REPORT_MD)
    storage.write_text_atomic(files[REPORT_JSON], json.dumps(report, indent=2) + "\n")
    storage.write_text_atomic(files[REPORT_MD], render_markdown(report) + "\n")
    return EvaluationReport(report, report_dir, files)


def summary_text(report: Dict[str, Any]) -> str:
    """A few lines for the terminal: the per-policy table and the population numbers."""
    from rllib_sipo.population.progress import markdown_table

    landmarks = report[LANDMARKS] is not None
    headers = ["policy", "return", "success", "length"] + (["landmarks"] if landmarks else [])
    rows = []
    for entry in report[POLICIES]:
        row = [str(entry[POLICY]), _fmt(entry[RETURN_MEAN]), _fmt(entry[SUCCESS_RATE]), _fmt(entry[LENGTH_MEAN])]
        if landmarks:
            row.append(_counts_text(entry[LANDMARK_COUNTS]))
        rows.append(row)
    lines = [markdown_table(headers, rows)]
    population = report[POPULATION_DIVERSITY]
    lines.append(f"population diversity det(K) = {_fmt(population[DET_K], 4)} (sigma_hat {population[SIGMA_HAT]:g})")
    if landmarks:
        lines.append(
            f"distinct main outcomes (landmark reached, per agent in multi-agent envs): "
            f"{report[LANDMARKS][DISTINCT_MAIN_LANDMARKS]}; landmarks in the env: {report[LANDMARKS][NUM_LANDMARKS]}"
        )
    return "\n".join(lines)
