"""Rollouts of every policy of a population run, and the diversity measures computed on them.

What ``rllib-sipo evaluate RUN_DIR`` measures (paper Sec. 4.2, App. B.2, Table 1):

1. **Loading.** Every *finished* policy of the run's manifest (``population.json``, see
   :mod:`rllib_sipo.population.manifest`) is restored from its final checkpoint without building the whole
   algorithm (no learner group, no Ray cluster, no archive reads by a learner): the algorithm config
   comes from the checkpoint itself (RLlib's ``class_and_ctor_args.pkl``, the file
   ``Algorithm.from_checkpoint`` reads), with the archive paths re-rooted at the run directory as the
   manifest records them (so a moved or synced run directory still loads); a fresh local env runner
   (:func:`rllib_sipo.algorithm.collect.sampling_env_runner`) gets the checkpoint's env-runner (connector)
   state and the trained RLModule weights from ``learner_group/learner/rl_module``. The env runners
   of a checkpoint hold no weights (the learners own them), which is why the weights come from there.
2. **Rollouts.** ``N`` whole episodes per policy, greedy (deterministic, ``explore=False``) by default:
   the strategy a policy has learned, not its exploration noise. ``explore=True`` samples actions
   (what the archives hold, Alg. 1 line 30).
3. **Per policy.** Episode return (summed over agents for multi-agent envs, as RLlib reports it),
   success rate (:data:`SUCCESS_DEFINITION`), episode length, and for the navigation envs which
   landmark the episode ended on and how often (paper Table 1 counts landmarks reached).
4. **Pairwise state-based diversity** (Sec. 4.2: state distances, not action distances): the earth
   mover's distance (:func:`rllib_sipo.evaluation.metrics.state_emd`, exact optimal transport, Euclidean cost)
   between two policies' visited states, divided by the number of states matched, i.e. the mean
   distance a visited state must move, the 1-Wasserstein distance of the two state distributions.
   Computed twice: on all reached states (each policy's pooled states, uniformly subsampled to at most
   ``max_states`` so the exact transport stays affordable) and on the episodes' final states only (what
   ``intrinsic_reward_at="episode_end"`` constrains, and where a navigation strategy shows).
5. **Population diversity** ``det(K)`` (App. B.2, Eq. 9): ``K_ij`` is the RBF similarity of policies
   ``i`` and ``j`` at the same timestep, averaged over time
   (:func:`rllib_sipo.evaluation.metrics.population_kernel_matrix`); Eq. 9's expectation over paired rollouts is
   the mean of that matrix over the ``N`` episode pairs (episode ``k`` of every policy together).
   ``sigma_hat`` defaults to :data:`DEFAULT_SIGMA_HAT`.

The states compared are the run's own diversity features (``diversity_features`` of the config, one
step, no stacking: the quantity SIPO trained to make different, e.g. the agent's ``(x, y)`` in the
navigation tuned examples). Multi-agent episodes use the per-agent features side by side, or one
copy when every agent sees the same vector (a global state, Sec. 5.2).

Everything here reads the run directory; nothing in it is written (``rllib_sipo.evaluation.report`` writes the
report directory).
"""

from __future__ import annotations

import json
import os
import pickle
import posixpath
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

from rllib_sipo.algorithm.joint_population import member_index, play_as_member, user_env
from rllib_sipo.archives import storage
from rllib_sipo.evaluation.defaults import (  # in a module without Ray or torch: the CLI's help needs neither
    DEFAULT_EPISODES,
    DEFAULT_MAX_STATES,
    DEFAULT_SEED,
    DEFAULT_SIGMA_HAT,
)
from rllib_sipo.population import manifest as M
from rllib_sipo.population.experiment import CONFIG_DELTA

SUCCESS_DEFINITION = (
    "an episode succeeds when it terminates (rather than being truncated at the step limit): in "
    "Navigation2D the agent touched a landmark, in GridWorld it reached the goal, in CooperativeLandmarks "
    "every agent covers a landmark"
)
NO_LANDMARK_LABEL = "none"

#: Env kinds the plots and the landmark counts know (anything else: generic).
ENV_NAVIGATION = "navigation"
ENV_COOPERATIVE_LANDMARKS = "cooperative_landmarks"
ENV_GRID = "grid"
ENV_GENERIC = "generic"

_INFO_LANDMARK = "landmark"  # rllib_sipo.envs.navigation.INFO_LANDMARK
_INFO_OCCUPIED_LANDMARK = "occupied_landmark"  # rllib_sipo.envs.multi_agent.INFO_OCCUPIED_LANDMARK
_INFO_AGENT_POSITION = "agent_position"


class EvaluationError(ValueError):
    """The run directory cannot be evaluated; the message names the path, the rule and the fix."""


@dataclass
class EnvLayout:
    """What the plots need to know about the env: its kind, arena, landmarks, grid size."""

    env_id: str
    kind: str
    env_config: Dict[str, Any]
    bounds: Optional[List[List[float]]] = None  # [[x_low, x_high], [y_low, y_high]] of the positions
    landmark_positions: Optional[List[List[float]]] = None
    landmark_size: Optional[float] = None
    agent_size: Optional[float] = None
    grid_size: Optional[int] = None
    randomized_layout: bool = False

    def to_dict(self) -> Dict[str, Any]:
        return {k: v for k, v in self.__dict__.items()}


@dataclass
class PolicyRollouts:
    """``N`` evaluation episodes of policy ``policy`` (1-based, the manifest's ``policy``)."""

    policy: int
    checkpoint_path: str  # relative to the run directory, as in the manifest
    returns: np.ndarray  # (N,) env return per episode (summed over agents)
    lengths: np.ndarray  # (N,) env steps per episode
    terminated: np.ndarray  # (N,) bool
    features: List[np.ndarray]  # per episode (T + 1, d): diversity features of every state, start included
    positions: Optional[List[np.ndarray]]  # per episode (T + 1, n_agents, 2), or None if the env gives none
    landmarks: Optional[List[str]] = None  # per episode: landmark label it ended on (navigation envs)
    record: Dict[str, Any] = field(default_factory=dict)  # the manifest record of the policy

    @property
    def num_episodes(self) -> int:
        return len(self.returns)

    def reached_states(self) -> np.ndarray:
        """Every reached state ``s_{t+1}`` of every episode (the archive convention), ``(sum T, d)``."""
        return np.concatenate([f[1:] for f in self.features])

    def final_states(self) -> np.ndarray:
        """The last state of every episode, ``(N, d)``."""
        return np.stack([f[-1] for f in self.features])

    def landmark_counts(self) -> Optional[Dict[str, int]]:
        """``{label: episodes}`` in label order (``"none"`` last), or None for envs without landmarks."""
        if self.landmarks is None:
            return None
        counts: Dict[str, int] = {}
        for label in self.landmarks:
            counts[label] = counts.get(label, 0) + 1
        return dict(sorted(counts.items(), key=lambda kv: (kv[0] == NO_LANDMARK_LABEL, kv[0])))


@dataclass
class PopulationEvaluation:
    """The rollouts of every finished policy of one run directory, with the evaluation settings."""

    run_dir: str
    manifest: Dict[str, Any]
    layout: EnvLayout
    rollouts: List[PolicyRollouts]
    episodes: int
    explore: bool
    seed: int
    feature_spec: Dict[str, Any]
    skipped: List[str] = field(default_factory=list)  # policies not evaluated, and why

    @property
    def policies(self) -> List[int]:
        return [r.policy for r in self.rollouts]


# --------------------------------------------------------------------------------------------------
# Measures (pure numpy on the rollouts).
# --------------------------------------------------------------------------------------------------


def _subsample(states: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    if len(states) <= count:
        return states
    return states[np.sort(rng.choice(len(states), size=count, replace=False))]


def mean_emd_matrix(
    state_sets: Sequence[np.ndarray], *, max_states: Optional[int] = DEFAULT_MAX_STATES, seed: int = DEFAULT_SEED
) -> np.ndarray:
    """``D_ij = state_emd(A_i, A_j) / min(|A_i|, |A_j|)``: the mean transport distance between two state sets.

    Each set larger than ``max_states`` is first subsampled uniformly to ``max_states`` states (without
    replacement, generator ``seed``); sets of different sizes are compared as they are:
    :func:`rllib_sipo.evaluation.metrics.state_emd` solves the exact transport with uniform masses, and the
    division gives the 1-Wasserstein distance of the two empirical distributions. The matrix is
    symmetric by construction (each pair is computed once) with an exactly zero diagonal.
    """
    from rllib_sipo.evaluation.metrics import state_emd

    if max_states is not None and (isinstance(max_states, bool) or not isinstance(max_states, int) or max_states < 1):
        raise EvaluationError(
            f"max_states={max_states!r} is invalid: it must be an int >= 1 or None (all states). "
            f"Fix: pass e.g. max_states={DEFAULT_MAX_STATES}."
        )
    count = len(state_sets)
    matrix = np.zeros((count, count))
    for i in range(count):
        for j in range(i + 1, count):
            rng = np.random.default_rng([seed, i, j])
            a = _subsample(state_sets[i], max_states or len(state_sets[i]), rng)
            b = _subsample(state_sets[j], max_states or len(state_sets[j]), rng)
            matrix[i, j] = matrix[j, i] = state_emd(a, b) / min(len(a), len(b))
    return matrix


@dataclass(frozen=True)
class EvaluationScale:
    """The min-max bounds of one state's diversity features that policies 2..M trained with: the evaluation
    measures compare states in those units (``[-1, 1]`` over the population's feature scale), so ``sigma_hat``
    and the EMD mean the same on a 7 m maze as on the unit navigation square."""

    low: np.ndarray
    high: np.ndarray
    source: str

    def apply(self, states: np.ndarray) -> np.ndarray:
        """``states`` ``(n, d)`` (``d`` one state's feature dim, or a multiple: agents side by side) scaled."""
        from rllib_sipo.diversity.features import minmax_normalize

        states = np.asarray(states, dtype=np.float64)
        repeats = states.shape[-1] // len(self.low)
        return minmax_normalize(states, np.tile(self.low, repeats), np.tile(self.high, repeats))

    def fits(self, dim: int) -> bool:
        return dim >= len(self.low) and dim % len(self.low) == 0

    def describe(self) -> str:
        spans = ", ".join(f"[{lo:.3g}, {hi:.3g}]" for lo, hi in zip(self.low, self.high))
        return f"min-max normalized to [-1, 1] by the population's feature scale ({self.source}: {spans})"


def evaluation_scale(manifest: Dict[str, Any]) -> Optional[EvaluationScale]:
    """The feature scale policies 2..M trained with, for one state (None: raw features, as training used).

    The manifest's recorded scale (chosen after policy 1), else the config's ``feature_bounds`` under
    ``feature_normalization: minmax``. Bounds are per stacked feature dim (``state_stack`` blocks, oldest
    first); one state's bounds are the blocks' union. The tuned examples train on raw features
    (``feature_normalization: none``), so their evaluation is unchanged.
    """
    from rllib_sipo.diversity.feature_scale import FEATURE_SCALE

    config = manifest.get(M.CONFIG) or {}
    if config.get("feature_normalization", "minmax") != "minmax":
        return None
    recorded = manifest.get(FEATURE_SCALE)
    if recorded:
        low, high, source = recorded["low"], recorded["high"], f"{recorded.get('source', 'recorded')}".replace("_", " ")
    elif config.get("feature_bounds") is not None:
        (low, high), source = config["feature_bounds"], "feature_bounds"
    else:
        return None
    low, high = np.asarray(low, dtype=np.float64).ravel(), np.asarray(high, dtype=np.float64).ravel()
    stack = int(config.get("state_stack") or 1)
    if stack > 1 and len(low) % stack == 0:
        low, high = low.reshape(stack, -1).min(axis=0), high.reshape(stack, -1).max(axis=0)
    return EvaluationScale(low, high, source)


def population_kernel(
    rollouts: Sequence[PolicyRollouts],
    *,
    sigma_hat: float = DEFAULT_SIGMA_HAT,
    scale: Optional[EvaluationScale] = None,
) -> np.ndarray:
    """Eq. 9's ``K``: the mean over episode pairs ``k`` of ``population_kernel_matrix`` on episode ``k``
    of every policy (trajectories of different lengths are truncated to the shortest, App. B.2), on the
    features ``scale`` normalizes (raw without one)."""
    from rllib_sipo.evaluation.metrics import population_kernel_matrix

    pairs = min(r.num_episodes for r in rollouts)

    def states(f):
        return f if scale is None else scale.apply(f)

    return np.mean(
        [
            population_kernel_matrix([states(r.features[k]) for r in rollouts], sigma_hat=sigma_hat)
            for k in range(pairs)
        ],
        axis=0,
    )


def landmark_label_text(label: str) -> str:
    """Human-readable outcome: ``"2"`` -> ``"L2"``; ``"agent_0=1,agent_1=-"`` -> ``"agent_0→L1 agent_1→-"``."""
    if label == NO_LANDMARK_LABEL:
        return label
    if label.isdigit():
        return f"L{label}"
    parts = []
    for part in label.split(","):
        agent, _, landmark = part.partition("=")
        parts.append(f"{agent}→{'L' + landmark if landmark.isdigit() else landmark}")
    return " ".join(parts)


def distinct_main_landmarks(rollouts: Sequence[PolicyRollouts]) -> Optional[int]:
    """How many different landmarks the policies' most frequent outcomes are (Table 1's "landmarks
    discovered"); episodes that reach none do not count. None for envs without landmarks."""
    if any(r.landmarks is None for r in rollouts):
        return None
    mains = {main_landmark(r) for r in rollouts} - {None}
    return len(mains)


def main_landmark(rollouts: PolicyRollouts) -> Optional[str]:
    """The landmark label a policy reaches most often (ties: the lowest label); None if it reaches none."""
    counts = {k: v for k, v in (rollouts.landmark_counts() or {}).items() if k != NO_LANDMARK_LABEL}
    if not counts:
        return None
    return max(sorted(counts), key=lambda k: counts[k])


# --------------------------------------------------------------------------------------------------
# The run directory: manifest, checkpoints, env layout, learning curves.
# --------------------------------------------------------------------------------------------------


def load_manifest(run_dir: str) -> Dict[str, Any]:
    """The manifest of ``run_dir`` as a dict, or :class:`EvaluationError` saying what to pass instead."""
    run_dir = storage.normalize(run_dir)
    path = M.Manifest.path_in(run_dir)
    if not storage.exists(path):
        hint = ""
        if storage.is_dir(run_dir):
            subdirs = sorted(
                name
                for name in (os.listdir(run_dir) if not storage.is_uri(run_dir) else [])
                if os.path.isfile(os.path.join(run_dir, name, M.MANIFEST_FILE))
            )
            if subdirs:
                hint = f" It holds population runs in {subdirs[:5]}: pass one of them, e.g. {os.path.join(run_dir, subdirs[0])}."
            if os.path.isfile(os.path.join(run_dir, "sweep.json")):
                hint = " It is a sweep directory: pass one of its sample_<k>_... directories."
        raise EvaluationError(
            f"{path} does not exist: `rllib-sipo evaluate` needs a population run directory, the one holding "
            f"{M.MANIFEST_FILE} (<storage-path>/<experiment name>, printed by `rllib-sipo train`).{hint}"
        )
    try:
        manifest = M.Manifest.load(run_dir)
    except ValueError as error:
        raise EvaluationError(str(error)) from None
    return manifest.data


def finished_records(manifest: Dict[str, Any], policies: Optional[Sequence[int]] = None):
    """``(records to evaluate, notes on the ones skipped)``: finished policies with a checkpoint."""
    records, skipped = [], []
    wanted = set(policies) if policies else None
    known = {r[M.POLICY] for r in manifest[M.POLICIES]}
    if wanted and wanted - known:
        raise EvaluationError(
            f"policies {sorted(wanted - known)} are not in this run (its manifest has policies {sorted(known)}). "
            "Fix: pass --policies with indices from that list, or leave it out to evaluate every finished policy."
        )
    for record in manifest[M.POLICIES]:
        index = record[M.POLICY]
        if wanted and index not in wanted:
            continue
        if record.get(M.STATUS) != M.STATUS_FINISHED or not record.get(M.CHECKPOINT_PATH):
            skipped.append(f"policy {index}: status {record.get(M.STATUS)!r}, not finished (not evaluated)")
            continue
        records.append(record)
    if not records:
        raise EvaluationError(
            f"No finished policy to evaluate in {manifest.get(M.RUN_DIR)} ({'; '.join(skipped) or 'no policies'}). "
            "Fix: finish training first (rerun the same `rllib-sipo train` command: it resumes)."
        )
    return records, skipped


def confined_checkpoint(run_dir: str, relative: str, *, what: str = "checkpoint_path") -> str:
    """The checkpoint directory ``run_dir/relative``, refused (``storage.OutsideRunDirectory``) unless it
    and everything a loader could reach through it lie inside ``run_dir``: the directory itself once
    resolved (:func:`rllib_sipo.archives.storage.inside`) and every symlink under it. The only way the
    checkpoint loaders here get a path, because an RLlib checkpoint is a pickle: loading one runs its code.
    """
    checkpoint = storage.inside(run_dir, relative, what=what)
    leaving = storage.symlinks_leaving(run_dir, checkpoint) if storage.is_dir(checkpoint) else []
    if leaving:
        raise storage.OutsideRunDirectory(
            f"{what}={relative!r} holds symlinks that lead outside the run directory {run_dir} "
            f"({', '.join(leaving[:3])}{', ...' if len(leaving) > 3 else ''}): {storage.INSIDE_RULE}. Nothing was "
            "loaded. Fix: if you trust whoever wrote this run directory, replace the links by copies of their "
            "targets; otherwise do not use this run directory."
        )
    return checkpoint


def checkpoint_config(checkpoint_path: str, archives: Sequence[str], *, run_dir: Optional[str] = None):
    """The AlgorithmConfig a checkpoint was trained with, with ``archives`` replacing its archive paths.

    Reads RLlib's ``class_and_ctor_args.pkl``, as ``Algorithm.from_checkpoint`` does, and rebuilds the
    config the way ``Algorithm.__init__`` does from a dict. That file is a pickle: unpickling it runs
    whatever code it names, with your rights, so pass only checkpoints you trust as you would a script.
    With ``run_dir`` (what ``rllib-sipo evaluate`` passes), ``checkpoint_path`` is a path a run
    directory's manifest names, relative to it or absolute, and is refused
    (``storage.OutsideRunDirectory``) unless it lies inside ``run_dir`` (:func:`confined_checkpoint`):
    a run directory can aim a load only within itself.
    """
    from ray.rllib.utils.checkpoints import Checkpointable

    if run_dir is not None:
        checkpoint_path = confined_checkpoint(run_dir, checkpoint_path)
    filesystem, inner = storage.filesystem_and_path(checkpoint_path)
    ctor_file = posixpath.join(inner, Checkpointable.CLASS_AND_CTOR_ARGS_FILE_NAME)
    try:
        with filesystem.open_input_stream(ctor_file) as stream:
            info = pickle.load(stream)
    except FileNotFoundError:
        raise EvaluationError(
            f"{checkpoint_path} is not an RLlib checkpoint ({Checkpointable.CLASS_AND_CTOR_ARGS_FILE_NAME} is "
            "missing). The manifest's checkpoint_path must name the final checkpoint of the policy's training. Fix: "
            "restore the checkpoint directory, or retrain that policy in a new run directory."
        ) from None
    algo_cls = info["class"]
    args, kwargs = info["ctor_args_and_kwargs"]
    config = (list(args) or [kwargs.get("config")])[0]
    if isinstance(config, dict):
        default = algo_cls.get_default_config()
        config = default.from_state(config) if "class" in config else default.update_from_dict(config)
    config = config.copy(copy_frozen=False)
    if hasattr(config, "archives"):
        config.training(archives=list(archives))
    return config


def files_of_other_users(run_dir: str, policies: Optional[Sequence[int]] = None) -> Dict[int, List[str]]:
    """``{uid: [run-dir relative paths]}`` of what ``rllib-sipo evaluate`` would load from a local
    ``run_dir`` (the directory, its manifest, every file under the finished policies' checkpoints) that
    belongs to another user than this process's. Empty for remote storage, and where the run directory
    cannot be read (evaluation then says why). A checkpoint is a pickle: loading one written by someone
    else runs their code with your rights, which is why ``evaluate`` says so when this is not empty.
    """
    run_dir = storage.normalize(run_dir)
    if storage.is_uri(run_dir) or not hasattr(os, "getuid"):
        return {}
    try:
        records, _ = finished_records(load_manifest(run_dir), policies)
        checkpoints = [confined_checkpoint(run_dir, r[M.CHECKPOINT_PATH]) for r in records]
    except (EvaluationError, ValueError):
        return {}
    paths = [run_dir, M.Manifest.path_in(run_dir)]
    for checkpoint in checkpoints:
        paths.append(checkpoint)
        for parent, names, files in os.walk(checkpoint):
            paths += [os.path.join(parent, name) for name in names + files]
    me, found = os.getuid(), {}
    for path in paths:
        try:
            owner = os.lstat(path).st_uid
        except OSError:
            continue
        if owner != me:
            found.setdefault(owner, []).append(os.path.relpath(path, run_dir))
    return found


def _load_runner(run_dir: str, record: Dict[str, Any], seed: Optional[int] = None):
    """A local env runner holding the trained policy of ``record`` (see the module docstring, step 1).

    ``seed`` replaces the training seed: the runner seeds its env's first reset and the global
    numpy/torch generators (action sampling) with it.
    """
    from ray.rllib.core import COMPONENT_ENV_RUNNER, COMPONENT_LEARNER, COMPONENT_LEARNER_GROUP, COMPONENT_RL_MODULE
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModule

    from rllib_sipo.algorithm.collect import sampling_env_runner

    what = f"policy {record[M.POLICY]}'s checkpoint_path"
    checkpoint = confined_checkpoint(run_dir, record[M.CHECKPOINT_PATH], what=what)
    if not storage.exists(checkpoint):
        raise EvaluationError(
            f"Policy {record[M.POLICY]}'s checkpoint {checkpoint} (population.json: {record[M.CHECKPOINT_PATH]!r}, "
            "relative to the run directory) does not exist. Fix: restore it, or evaluate the other policies with "
            "--policies."
        )
    archives = [
        storage.inside(run_dir, a, what=f"policy {record[M.POLICY]}'s {M.ARCHIVES_USED}")
        for a in (record.get(M.ARCHIVES_USED) or [])
    ]
    config = checkpoint_config(record[M.CHECKPOINT_PATH], archives, run_dir=run_dir)
    if seed is not None:
        config.debugging(seed=seed)
    if record.get(M.MEMBER):  # PBT: every policy is a member module of one joint checkpoint; roll out this one
        play_as_member(config, member_index(record[M.MEMBER]))
    relative = record[M.CHECKPOINT_PATH]
    runner = sampling_env_runner(config)
    try:
        runner.restore_from_path(confined_checkpoint(run_dir, storage.join(relative, COMPONENT_ENV_RUNNER), what=what))
        module = MultiRLModule.from_checkpoint(
            confined_checkpoint(
                run_dir,
                storage.join(relative, COMPONENT_LEARNER_GROUP, COMPONENT_LEARNER, COMPONENT_RL_MODULE),
                what=what,
            )
        )
        runner.set_state({COMPONENT_RL_MODULE: module.get_state(inference_only=True)})
    except BaseException:
        runner.stop()
        raise
    return runner, config


def env_layout(config) -> EnvLayout:
    """The env's kind and geometry, from its name and env config (landmarks as the env draws them)."""
    env, env_config = user_env(config)  # a PBT config's own env is its JointPopulationEnv wrapper
    env_id = env if isinstance(env, str) else getattr(env, "__name__", str(env))
    from rllib_sipo.envs import CooperativeLandmarks, GridWorld, Navigation2D
    from rllib_sipo.envs import registration as R

    if env_id in (R.NAVIGATION_2D_RLLIB_NAME, R.NAVIGATION_2D_GYM_ID) or env is Navigation2D:
        instance = Navigation2D(**env_config)
        return EnvLayout(
            env_id,
            ENV_NAVIGATION,
            env_config,
            [[-1.0, 1.0], [-1.0, 1.0]],
            instance.landmark_positions.tolist(),
            instance.landmark_size,
            instance.agent_size,
            randomized_layout=instance.randomize_layout_each_episode,
        )
    if env_id == R.COOPERATIVE_LANDMARKS_RLLIB_NAME or env is CooperativeLandmarks:
        instance = CooperativeLandmarks(**env_config)
        return EnvLayout(
            env_id,
            ENV_COOPERATIVE_LANDMARKS,
            env_config,
            [[-1.0, 1.0], [-1.0, 1.0]],
            instance.landmark_positions.tolist(),
            instance.landmark_size,
            instance.agent_size,
        )
    if env_id in (R.GRID_WORLD_RLLIB_NAME, R.GRID_WORLD_GYM_ID) or env is GridWorld:
        instance = GridWorld(**env_config)
        half = 0.5
        return EnvLayout(env_id, ENV_GRID, env_config, [[-half, instance.size - half]] * 2, grid_size=instance.size)
    return EnvLayout(env_id, ENV_GENERIC, env_config)


# --------------------------------------------------------------------------------------------------
# Episodes -> PolicyRollouts.
# --------------------------------------------------------------------------------------------------


def _agent_episodes(episode):
    if hasattr(episode, "agent_episodes"):
        return [episode.agent_episodes[a] for a in sorted(episode.agent_episodes, key=str)]
    return [episode]


def _episode_features(episode, spec) -> np.ndarray:
    from rllib_sipo.diversity.features import episode_state_features

    per_agent = [
        np.asarray(episode_state_features(sa, spec, 1), dtype=np.float64)
        for sa in _agent_episodes(episode)
        if len(sa) > 0
    ]
    if len(per_agent) == 1:
        return per_agent[0]
    length = min(len(f) for f in per_agent)
    per_agent = [f[:length] for f in per_agent]
    if all(np.array_equal(per_agent[0], f) for f in per_agent[1:]):
        return per_agent[0]  # a global state: every agent sees the same vector
    return np.concatenate(per_agent, axis=1)


def _episode_positions(episode, layout: EnvLayout) -> Optional[np.ndarray]:
    """``(T + 1, n_agents, 2)``: info ``agent_position`` where the env gives it, the cell in GridWorld."""
    agents = [sa for sa in _agent_episodes(episode) if len(sa) > 0]
    per_agent = []
    for sa in agents:
        infos = sa.get_infos()
        if infos and all(isinstance(i, dict) and _INFO_AGENT_POSITION in i for i in infos):
            per_agent.append(np.asarray([i[_INFO_AGENT_POSITION] for i in infos], dtype=np.float64).reshape(-1, 2))
        elif layout.kind == ENV_GRID:
            per_agent.append(np.asarray(sa.get_observations(), dtype=np.float64).reshape(-1, 2))
        else:
            return None
    length = min(len(p) for p in per_agent)
    return np.stack([p[:length] for p in per_agent], axis=1)


def _episode_landmark(episode, layout: EnvLayout) -> Optional[str]:
    """Navigation2D: the landmark touched at the last step; CooperativeLandmarks: each agent's landmark."""
    if layout.kind == ENV_NAVIGATION:
        last = _agent_episodes(episode)[0].get_infos()[-1]  # PBT plays the env as its one agent
        landmark = int(last.get(_INFO_LANDMARK, -1))
        return str(landmark) if landmark >= 0 else NO_LANDMARK_LABEL
    if layout.kind == ENV_COOPERATIVE_LANDMARKS:
        labels = []
        for agent_id in sorted(episode.agent_episodes, key=str):
            infos = episode.agent_episodes[agent_id].get_infos()
            landmark = int(infos[-1].get(_INFO_OCCUPIED_LANDMARK, -1)) if infos else -1
            labels.append(f"{agent_id}={landmark if landmark >= 0 else '-'}")
        return ",".join(labels) if any(not label.endswith("=-") for label in labels) else NO_LANDMARK_LABEL
    return None


def episodes_to_rollouts(episodes, *, policy: int, record: Dict[str, Any], spec, layout: EnvLayout) -> PolicyRollouts:
    """Turns RLlib episodes (single- or multi-agent) into a :class:`PolicyRollouts`."""
    returns = np.asarray([float(e.get_return()) for e in episodes])
    lengths = np.asarray([int(e.env_steps()) if hasattr(e, "env_steps") else len(e) for e in episodes])
    terminated = np.asarray([bool(e.is_terminated) for e in episodes])
    features = [_episode_features(e, spec) for e in episodes]
    positions = [_episode_positions(e, layout) for e in episodes]
    landmarks = [_episode_landmark(e, layout) for e in episodes]
    return PolicyRollouts(
        policy=policy,
        checkpoint_path=record.get(M.CHECKPOINT_PATH) or "",
        returns=returns,
        lengths=lengths,
        terminated=terminated,
        features=features,
        positions=None if any(p is None for p in positions) else positions,
        landmarks=None if any(landmark is None for landmark in landmarks) else landmarks,
        record=record,
    )


def evaluate_population(
    run_dir: str,
    *,
    episodes: int = DEFAULT_EPISODES,
    explore: bool = False,
    policies: Optional[Sequence[int]] = None,
    seed: int = DEFAULT_SEED,
) -> PopulationEvaluation:
    """Rolls out every finished policy of the run directory ``episodes`` times (module docstring).

    Args:
        run_dir: a population run directory (the one holding ``population.json``).
        episodes: whole episodes per policy, >= 1.
        explore: sample actions (True) or take the deterministic action (False, default).
        policies: 1-based indices to evaluate (default: every finished one).
        seed: seed of each evaluation env runner's env and action sampling (``seed + i - 1`` for
            policy ``i``), so a rerun gives the same episodes. (Multi-agent runs with ``explore``:
            RLlib visits agents in set order, which depends on ``PYTHONHASHSEED``, so the sampled
            episodes repeat only within one process or with that variable fixed; ``rllib-sipo evaluate``
            fixes it, see :mod:`rllib_sipo.population.hash_seed`.)
    """
    from rllib_sipo.diversity.features import FeatureSpec

    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise EvaluationError(
            f"episodes={episodes!r} is invalid: it must be an int >= 1. Fix: pass e.g. --episodes 10."
        )
    run_dir = storage.normalize(run_dir)
    manifest = load_manifest(run_dir)
    records, skipped = finished_records(manifest, policies)
    rollouts: List[PolicyRollouts] = []
    layout = None
    spec = None
    for record in records:
        index = record[M.POLICY]
        runner, config = _load_runner(run_dir, record, seed=seed + index - 1)
        try:
            if layout is None:
                layout = env_layout(config)
                spec = FeatureSpec(getattr(config, "diversity_features", None))
            sampled = runner.sample(num_episodes=episodes, explore=explore)
        finally:
            runner.stop()
        rollouts.append(episodes_to_rollouts(sampled, policy=index, record=record, spec=spec, layout=layout))
    return PopulationEvaluation(run_dir, manifest, layout, rollouts, episodes, explore, seed, spec.to_dict(), skipped)


# --------------------------------------------------------------------------------------------------
# Learning curves from the Tune results of every policy.
# --------------------------------------------------------------------------------------------------

RESULT_FILE = "result.json"


@dataclass
class LearningCurve:
    """One policy's training results, one entry per training iteration: env steps, mean return and
    every ``lambda_j`` and ``D_j``."""

    policy: int
    env_steps: List[float]
    returns: List[Optional[float]]
    lambdas: Dict[str, List[Optional[float]]]  # keyed "j" (or "<module>/j"), as the manifest
    diversities: Dict[str, List[Optional[float]]]
    delta: Optional[float]


def read_learning_curves(run_dir: str, manifest: Dict[str, Any]) -> List[LearningCurve]:
    """Reads every finished or trained policy's Tune ``result.json`` (JSON lines, one per training
    iteration) from the trial directory the manifest records (``trial_path``)."""
    from rllib_sipo.algorithm import constants as C
    from rllib_sipo.population import progress

    curves = []
    for record in manifest[M.POLICIES]:
        trial = record.get(M.TRIAL_PATH)
        if not trial:
            continue
        path = storage.inside(run_dir, storage.join(trial, RESULT_FILE), what=f"policy {record[M.POLICY]}'s trial_path")
        if not storage.exists(path):
            continue
        steps, returns = [], []
        lambdas: Dict[str, List[Optional[float]]] = {}
        diversities: Dict[str, List[Optional[float]]] = {}
        results = [json.loads(line) for line in storage.read_text(path).splitlines() if line.strip()]
        for row, result in enumerate(results):
            steps.append(progress.as_float(progress.lookup(result, progress.ENV_STEPS_KEY)))
            returns.append(progress.as_float(progress.lookup(result, progress.RETURN_KEY)))
            flat = progress.flatten_sipo(result.get(C.RESULTS_KEY) or {})
            for target, name in ((lambdas, C.LAMBDA), (diversities, C.DIVERSITY)):
                for key, value in progress.per_archive(flat, name).items():
                    target.setdefault(key, [None] * row).append(value)
            for target in (lambdas, diversities):
                for values in target.values():
                    values.extend([None] * (row + 1 - len(values)))
        delta = (record.get(M.CONFIG) or {}).get(CONFIG_DELTA)
        curves.append(LearningCurve(record[M.POLICY], steps, returns, lambdas, diversities, progress.as_float(delta)))
    return curves
