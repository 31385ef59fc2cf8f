"""``delta: auto`` chooses SIPO-RBF's ``diversity_aggregate`` from how archive 1's episodes end.

Where archived episodes end by themselves at a goal (the terminated ones return more than those cut by the
time limit, or none was cut), the sum over the episode; where running to the time limit is the task (the
truncated episodes return at least as much: a survival task such as CartPole, even while policy 1 still
drops the pole in most episodes), the excess (``D`` per step, each step paid ``r_t - delta``):
under the sum, dropping the pole early would pay a policy for failing (docs/results/own_envs.md). Chosen
once after policy 1, recorded in the manifest's calibration with ``delta`` measured in the same aggregate
and ``alpha`` balanced per step, and used by policies 2..M only.

Seen failing: with ``policy_base_config`` ignoring the recorded aggregate, policy 2 keeps "sum"; with the
probe built before the aggregate is set, the recorded ``delta`` is the sum's (about 6x the mean's here).
"""

import os

import numpy as np
import pytest

from rllib_sipo.archives.format import ArchiveMetadata, write_archive
from rllib_sipo.diversity.calibration import EXCESS_C2
from rllib_sipo.population import calibration as CAL
from rllib_sipo.population import manifest as M
from rllib_sipo.population.auto_calibration import choose_after_first_policy, policy_base_config
from rllib_sipo.population.experiment import SIPOPopulationSettings, build_sipo_config
from rllib_sipo.population.population_plan import plan_population
from rllib_sipo.population.run_layout import RunLayout
from tests.tiny import NAVIGATION, TINY_CONFIG

EPISODE_STEPS = 6
#: Every-step scoring of the agent's position, bounds given (no feature scale to choose), alpha by hand.
EVERY_STEP = {
    **{k: v for k, v in TINY_CONFIG.items() if k not in ("intrinsic_reward_at", "delta", "feature_normalization")},
    "env": NAVIGATION,
    "feature_bounds": [[-1.0, -1.0], [1.0, 1.0]],
    "delta": "auto",
    "alpha": 0.5,
    "archive_start_fraction": 0.0,
}


def write_archive_ending(path, terminated_episodes, returns=(1.0, 0.0), num_episodes=4, seed=0):
    """``num_episodes`` random-walk episodes of ``EPISODE_STEPS`` states; the first ``terminated_episodes``
    of them terminate at their last step, the others are truncated there. ``returns``: the episode return
    of a terminated and of a truncated episode (by default a goal task's: reaching the goal pays)."""
    rng = np.random.default_rng(seed)
    features = np.cumsum(rng.normal(0, 0.1, (num_episodes, EPISODE_STEPS, 2)), axis=1).reshape(-1, 2)
    last = np.tile(np.arange(EPISODE_STEPS) == EPISODE_STEPS - 1, num_episodes)
    terminated = last & (np.repeat(np.arange(num_episodes), EPISODE_STEPS) < terminated_episodes)
    meta = ArchiveMetadata(
        feature_spec={"kind": "indices", "arg": [0, 1]},
        feature_dim=2,
        state_stack=1,
        env_id=NAVIGATION,
        policy_index=1,
        seed=seed,
    )
    write_archive(
        str(path),
        features=features.astype(np.float32),
        episode_ids=np.repeat(np.arange(num_episodes), EPISODE_STEPS),
        timesteps=np.tile(np.arange(EPISODE_STEPS), num_episodes),
        rewards=np.zeros(len(features)),
        episode_returns=np.where(np.repeat(np.arange(num_episodes), EPISODE_STEPS) < terminated_episodes, *returns),
        is_last=last,
        terminated=terminated,
        metadata=meta,
    )
    return str(path)


GOAL, SURVIVAL = (1.0, 0.0), (100.0, 500.0)  # (terminated, truncated) returns: a goal reached, a pole held


@pytest.mark.parametrize(
    "terminated, returns, aggregate",
    [
        (4, GOAL, "sum"),  # every episode ended by itself
        (4, SURVIVAL, "sum"),
        (2, GOAL, "sum"),  # the terminated episodes reached the goal, the truncated ones did not
        (1, GOAL, "sum"),
        (3, SURVIVAL, "excess"),  # the pole dropped in 3 of 4, the truncated one held it: a survival task
        (1, SURVIVAL, "excess"),
        (2, (0.0, 0.0), "excess"),  # no reward for ending: running on costs nothing
        (0, GOAL, "excess"),  # every episode ran to the time limit
    ],
)
def test_the_sum_unless_running_to_the_time_limit_returns_at_least_as_much(tmp_path, terminated, returns, aggregate):
    endings = CAL.aggregate_for_endings(write_archive_ending(tmp_path / "a.parquet", terminated, returns))
    assert (endings.episodes, endings.terminated, endings.aggregate) == (4, terminated, aggregate)
    assert f"{terminated} of archive 1's 4 episodes terminated (mean return " in endings.describe()
    if 0 < terminated < 4:
        assert (endings.terminated_return, endings.truncated_return) == returns


def test_only_an_aggregate_the_user_left_out_under_every_step_rbf_scoring():
    assert CAL.chosen_from_archive({"delta": "auto"}) == [CAL.AGGREGATE_SETTING]
    assert CAL.chosen_from_archive({"delta": "auto", "rbf_reward_form": "log"}) == [CAL.AGGREGATE_SETTING]
    for config in (
        {"delta": "auto", "diversity_aggregate": "sum"},  # written by the user: kept
        {"delta": -3.0},  # no calibration at all
        {"delta": "auto", "diversity_measure": "wd"},  # SIPO-WD: always the mean
        {"delta": "auto", "intrinsic_reward_at": "episode_end"},  # one state per episode: sum = mean
        {"delta": "auto", "constraint_mode": "filter"},
    ):
        assert CAL.chosen_from_archive(config) == [], config


def _population_after_policy_1(tmp_path, terminated, config=EVERY_STEP, returns=GOAL):
    """A population whose policy 1 finished with an archive whose episodes end as given, calibrated."""
    run_dir = str(tmp_path / "run")
    os.makedirs(os.path.join(run_dir, "archives"))
    archive = write_archive_ending(os.path.join(run_dir, "archives", "archive_1.parquet"), terminated, returns)
    plan = plan_population(
        dict(config), {"num_env_steps_sampled_lifetime": 100}, SIPOPopulationSettings(num_policies=2)
    )
    manifest = M.Manifest.create(run_dir, {})
    manifest.ensure_policy(1)[M.ARCHIVE_PATH] = os.path.relpath(archive, run_dir)
    choose_after_first_policy(plan, manifest, RunLayout(run_dir), False, "")
    return plan, manifest, archive


def test_a_survival_archive_gives_policy_2_the_excess_and_delta_in_its_units(tmp_path):
    plan, manifest, archive = _population_after_policy_1(tmp_path, terminated=1, returns=SURVIVAL)
    assert plan.from_archive == [CAL.AGGREGATE_SETTING]
    calibration = manifest.data[CAL.CALIBRATION]
    assert calibration[CAL.AGGREGATE_SETTING] == "excess"
    assert policy_base_config(plan, 1, manifest)[CAL.AGGREGATE_SETTING] == "sum"  # policy 1: the default
    second = policy_base_config(plan, 2, manifest)
    assert second[CAL.AGGREGATE_SETTING] == "excess" and second["delta"] == calibration["delta"]
    # delta is archive 1's rule in the per-step units, recomputed here, and not the sum's.
    for aggregate in ("excess", "sum"):
        probe = build_sipo_config({**plan.base_config, "delta": 1.0, "diversity_aggregate": aggregate, "archives": []})
        again = CAL.auto_calibration(probe, archive, delta=None)
        if aggregate == "excess":
            assert again.delta == pytest.approx(calibration["delta"])
        else:
            assert again.delta == pytest.approx(EPISODE_STEPS * calibration["delta"], rel=0.05)
    # alpha: auto under the excess balances the per-step gap over an average episode (6 steps) with c2 = 2,
    # the gap measured from the paper form's lowest per-step D (-1), not from the self-level.
    probe = build_sipo_config({**plan.base_config, "delta": 1.0, "diversity_aggregate": "excess", "archives": []})
    chosen = CAL.auto_calibration(probe, archive, policy_returns=[0.0, 12.0])
    assert chosen.balance_level == -1.0 and chosen.level > -1.0
    gap = chosen.delta - (-1.0)
    assert chosen.c2 == EXCESS_C2 and chosen.alpha == pytest.approx(12.0 / (EXCESS_C2 * probe.multiplier_max * gap * 6))
    events = [e[M.EVENT_DETAIL] for e in manifest.policy(1)[M.EVENTS] if e[M.EVENT_NAME] == CAL.EVENT_CALIBRATED]
    assert len(events) == 1 and "diversity_aggregate excess: 1 of archive 1's 4 episodes terminated" in events[0]


def test_a_goal_archive_keeps_the_sum_and_a_written_aggregate_is_never_replaced(tmp_path):
    plan, manifest, _ = _population_after_policy_1(tmp_path / "goal", terminated=3)
    assert manifest.data[CAL.CALIBRATION][CAL.AGGREGATE_SETTING] == "sum"
    assert policy_base_config(plan, 2, manifest)[CAL.AGGREGATE_SETTING] == "sum"
    written = {**EVERY_STEP, "diversity_aggregate": "sum"}
    plan, manifest, _ = _population_after_policy_1(tmp_path / "written", terminated=0, config=written)
    assert plan.from_archive == [] and CAL.AGGREGATE_SETTING not in manifest.data[CAL.CALIBRATION]
    assert policy_base_config(plan, 2, manifest)[CAL.AGGREGATE_SETTING] == "sum"


def test_a_run_calibrated_before_the_rule_keeps_the_sum_on_resume(tmp_path):
    plan, manifest, _ = _population_after_policy_1(tmp_path, terminated=0)
    del manifest.data[CAL.CALIBRATION][CAL.AGGREGATE_SETTING]  # what an older version recorded
    assert policy_base_config(plan, 2, manifest)[CAL.AGGREGATE_SETTING] == "sum"
