"""Every string name SIPO puts into batches, shared data, results and archives, defined once.

Metric keys are documented (with their meaning) in ``docs/metrics.md``; per-archive keys are built
with :func:`per_archive_key` so that archive ``j`` (1-based, as in the paper) always reads ``<name>_<j>``.
"""

# --- Learner batch columns (written by the learner connector pieces, read by the loss). -------------
#: (B, K) float32: intrinsic reward of every timestep against every archive (0 on the artificial step).
INTRINSIC_REWARDS = "sipo_intrinsic_rewards"
#: (B, 1 + K) float32: GAE value targets of the env head (column 0) and of each archive head.
MULTI_HEAD_VALUE_TARGETS = "sipo_value_targets"
#: (B, D) float32 (SIPO-WD only): normalized stacked features of the state each step reached.
FEATURES = "sipo_features"
#: (B,) bool (SIPO-WD only): rows whose state is scored by the intrinsic reward.
SCORED_MASK = "sipo_scored_mask"
#: (B,) float32 (constraint_mode="filter" only): 1 keeps the row's task reward, 0 removes it (reward switching).
TASK_REWARD_MASK = "sipo_task_reward_mask"

# --- Keys of the connector pipeline's `shared_data` dict. --------------------------------------------
#: list of per-episode stacked feature arrays, in `single_agent_episode_iterator` order.
SHARED_EPISODE_FEATURES = "sipo_episode_features"
#: list of bools: whether the chunk's last step ends the episode (terminated or env-truncated).
SHARED_EPISODE_ENDS = "sipo_episode_ends"

# --- Learner metric keys (logged by the connector and the learner, per module id). ------------------
DIVERSITY_SUM = "sipo_episode_diversity_sum"  # sum over complete episodes of sum_t r_int_j (per archive)
NUM_COMPLETE_EPISODES = "sipo_num_complete_episodes"
INTRINSIC_REWARD_SUM = "sipo_intrinsic_reward_sum"  # sum of r_int_j over scored states (per archive)
NUM_SCORED_STATES = "sipo_num_scored_states"
DIVERSITY_QUANTILE = "sipo_episode_diversity_quantile"  # diversity_quantile q: q-quantile of episode D (per archive)
WD_CRITIC_LOSS = "sipo_wd_critic_loss"  # per archive
VALUE_LOSS_PER_HEAD = "sipo_vf_loss_head"  # per head: head 0 = env, head j = archive j
# constraint_mode="filter" only (reward switching), reduce="sum":
NUM_JUDGED_TRAJECTORIES = "sipo_num_judged_trajectories"  # episode chunks with a scored step
NUM_ACCEPTED_TRAJECTORIES = "sipo_num_accepted_trajectories"  # judged chunks novel against every archive
NUM_NOVEL_TRAJECTORIES = "sipo_num_novel_trajectories"  # per archive: judged chunks with D_j(tau) >= delta
# diversity_measure="mmd" (DIPG): MMD^2 of the batch's scored states against archive j (mean over
# learner batches), and how many batches chose archive j as the closest one.
MMD2_BATCH = "sipo_mmd2"  # per archive
CLOSEST_ARCHIVE_COUNT = "sipo_closest_archive_count"  # per archive
# Policy 1 of a population without feature_bounds (FeatureRange): per stacked feature dim d, the smallest
# and largest value over the batch's states (reduce="min" / "max"), logged under FEATURE_RANGE_MODULE.
FEATURE_RANGE_LOW = "sipo_visited_low"
FEATURE_RANGE_HIGH = "sipo_visited_high"
FEATURE_RANGE_MODULE = "sipo_visited_states"
# diversity_measure="dvd" (DvD), reduce="sum", logged under DVD_MODULE: the population's log det K of each
# learner batch, and the number of batches that had one.
DVD_LOG_DET_SUM = "sipo_dvd_log_det_sum"
DVD_BATCH_COUNT = "sipo_dvd_batches"
DVD_MODULE = "sipo_population"
# diversity_measure="smerl" (SMERL): the discriminator's cross-entropy and accuracy on the last minibatch's
# scored states it trained on (window 1), and (reduce="sum") the batch's scored states it assigned to their own
# latent before training on them, out of all of them.
SMERL_DISCRIMINATOR_LOSS = "sipo_smerl_discriminator_loss"
SMERL_DISCRIMINATOR_ACCURACY = "sipo_smerl_discriminator_accuracy"
SMERL_NUM_CORRECT = "sipo_smerl_num_correct"
SMERL_NUM_JUDGED = "sipo_smerl_num_judged"

# --- Driver-side result keys (under ``result["sipo"]``). ---------------------------------------------
RESULTS_KEY = "sipo"
LAMBDA = "lambda"  # Lagrange multiplier lambda_j after this iteration's dual step
LAMBDA_SPREAD = "lambda_spread"  # max - min of lambda_j over the learners (0 when they agree)
DIVERSITY = "diversity"  # measured per-episode diversity D_j this iteration
CONSTRAINT_SATISFIED = "constraint_satisfied"  # 1.0 if D_j >= delta else 0.0
INTRINSIC_REWARD = "intrinsic_reward_mean"  # mean r_int_j per timestep this iteration
NUM_ARCHIVES = "num_archives"
DUAL_UPDATE_SKIPPED = "dual_update_skipped"  # 1.0 when the batch had no complete episode
ACCEPTED_FRACTION = "accepted_fraction"  # constraint_mode="filter": judged trajectories keeping the task reward
NOVEL_FRACTION = "novel_fraction"  # constraint_mode="filter", per archive: judged trajectories novel against j
MMD2 = "mmd2"  # mmd (DIPG): MMD^2 against archive j this iteration
CLOSEST_FRACTION = "closest_fraction"  # mmd (DIPG): fraction of learner batches that chose archive j
DVD_WEIGHT = "dvd_weight"  # dvd: the diversity weight w the bandit chose for this iteration
DVD_ARM = "dvd_arm"  # dvd: the index of that arm in dvd_arms
DVD_FEEDBACK = "dvd_feedback"  # dvd: 1.0 if the population return beat the last 5 iterations' best, else 0.0
DVD_LOG_DET = "dvd_log_det"  # dvd: the population's log det K, mean over this iteration's learner batches
#: Algorithm-state key of DvD's bandit (``SIPO.get_state``): it survives checkpoints and restores.
DVD_BANDIT_STATE = "sipo_dvd_bandit"
DISCRIMINATOR_ACCURACY = "discriminator_accuracy"  # smerl: the discriminator's accuracy this iteration
#: Result names renamed in 0.1.0, ``{new: old}`` (``diversity_j`` was ``D_j``). The old name is still
#: logged beside the new one for one release (so TensorBoard views and stop criteria keep working), and
#: readers of result rows take the new name, else the old one (results written before the rename).
RENAMED_RESULT_NAMES = {DIVERSITY: "D"}

# --- Module buffers / attribute names (checkpointed with the RLModule state). -----------------------
MODULE_LAMBDAS = "sipo_lambdas"
MODULE_FEATURE_LOW = "sipo_feature_low"
MODULE_FEATURE_HIGH = "sipo_feature_high"
MODULE_WD_CRITICS = "sipo_wd_critics"
MODULE_SMERL_DISCRIMINATOR = "sipo_smerl_discriminator"  # SMERL's q(z | s) (training only)
MODULE_VALUE_MEAN = "sipo_value_mean"  # EMA of archive-head value targets (value normalization)
MODULE_VALUE_MEAN_SQ = "sipo_value_mean_sq"
MODULE_VALUE_DEBIAS = "sipo_value_debias"

# --- Model-config keys the config passes to the RLModule. --------------------------------------------
MODEL_NUM_ARCHIVES = "sipo_num_archives"
MODEL_FEATURE_DIM = "sipo_feature_dim"
MODEL_WD_HIDDEN = "sipo_wd_critic_hidden"
MODEL_USE_WD = "sipo_use_wd_critics"
MODEL_RECURRENT_LAYER = "sipo_recurrent_layer"
MODEL_SMERL_LATENTS = "sipo_smerl_latents"  # SMERL's M (0: no discriminator)

#: Optimizer name of the WD critics (one optimizer for all critics of a module).
WD_OPTIMIZER_NAME = "sipo_wd_critics"
#: Optimizer name of SMERL's discriminator.
SMERL_OPTIMIZER_NAME = "sipo_smerl_discriminator"


def per_archive_key(name: str, archive_index: int) -> str:
    """``per_archive_key("lambda", 1) == "lambda_1"``: archive indices are 1-based like the paper's j."""
    return f"{name}_{archive_index}"


def per_archive_value(results, name: str, archive_index: int, default=None):
    """``results[per_archive_key(name, j)]``, else the value under the name's old name
    (:data:`RENAMED_RESULT_NAMES`: a result row written before the rename), else ``default``."""
    for key in (name, RENAMED_RESULT_NAMES.get(name)):
        if key is not None and per_archive_key(key, archive_index) in results:
            return results[per_archive_key(key, archive_index)]
    return default


# --- Private config attributes. ------------------------------------------------------------------
#: With ``pbt_members`` (or ``smerl_latents``: latent member - 1): the member (1-based) whose rollouts a copied config samples (archive
#: collection, evaluation); unset = every member in turn.
ROLLOUT_MEMBER = "_sipo_rollout_member"
