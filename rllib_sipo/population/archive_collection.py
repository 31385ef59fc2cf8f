"""Archive ``i`` of a population: rolled out from policy ``i``'s final checkpoint, written once, summarized.

The archive is what the later policies train against (paper Alg. 1 l. 30), so it is written to a
temp name and renamed when whole; an archive found at its final name but not yet in the manifest (a
kill between the rename and the manifest save) is adopted after its checksum is read, and one that
cannot be read is set aside, never deleted. :func:`archive_summary` is what the manifest records of
an archive and what the resume check compares.
"""

from __future__ import annotations

import uuid
from typing import Any, Dict, Optional

import numpy as np

from rllib_sipo.archives import storage
from rllib_sipo.archives.format import ArchiveError
from rllib_sipo.population import manifest as M
from rllib_sipo.population.errors import PopulationError
from rllib_sipo.population.experiment import SIPOPopulationSettings
from rllib_sipo.population.run_layout import RunLayout, archive_path, partial_archive_prefix

#: Key of :func:`archive_summary`: the policy the archive says it holds (checked, not recorded).
POLICY_INDEX = "policy_index"


def archive_summary(path: str) -> Dict[str, Any]:
    """Checksum, size, mean episode return and mean final-state features of an archive."""
    from rllib_sipo.archives.format import read_archive

    archive = read_archive(path)
    last = archive.final_state_mask()
    returns = archive.table.column("episode_return").to_numpy(zero_copy_only=False)[last]
    features = archive.features[last][:, -archive.metadata.feature_dim :]
    return {
        M.ARCHIVE_CHECKSUM: archive.metadata.checksum,
        M.ARCHIVE_NUM_EPISODES: archive.metadata.num_episodes,
        M.ARCHIVE_NUM_STATES: archive.metadata.num_states,
        M.ARCHIVE_RETURN_MEAN: float(np.mean(returns)) if len(returns) else None,
        M.FINAL_STATE_FEATURES_MEAN: [float(x) for x in features.mean(axis=0)] if len(features) else None,
        POLICY_INDEX: archive.metadata.policy_index,
    }


def collect_policy_archive(
    manifest: M.Manifest,
    layout: RunLayout,
    settings: SIPOPopulationSettings,
    index: int,
    record: Dict[str, Any],
    member: Optional[int],
) -> None:
    """Writes archive ``index`` from the final checkpoint (to a temp name first, then renamed) and records it.

    ``member``: the PBT member whose rollouts make the archive (None: the run's only policy).
    """
    from rllib_sipo.algorithm.collect import collect_archive
    from rllib_sipo.algorithm.sipo import SIPO

    final = layout.archive(index)
    summary = None
    if storage.exists(final):
        # Written by an earlier attempt that was killed before the manifest said so.
        try:
            summary = archive_summary(final)
        except ArchiveError as error:
            # Never recorded, so nothing depends on it: set it aside (not deleted) and collect again.
            aside = storage.free_name(f"{final}.damaged")
            storage.move(final, aside)
            manifest.add_event(
                index, M.EVENT_RESTARTED, f"an unrecorded, unreadable archive was moved to {aside}: {error}"[:600]
            )
    if summary is not None:
        if summary[POLICY_INDEX] != index:
            raise PopulationError(
                f"{final} holds the archive of policy {summary[POLICY_INDEX]}, not {index}; it is not overwritten. "
                "Fix: move it away and rerun."
            )
        event, detail = M.EVENT_ARCHIVE_ADOPTED, f"{final} was complete (checksum verified)"
    else:
        archive_dir = layout.archive_dir
        storage.makedirs(archive_dir)
        layout.remove_partial_archives(index)
        partial = storage.join(archive_dir, f"{partial_archive_prefix(index)}{uuid.uuid4().hex[:8]}.parquet")
        algo = SIPO.from_checkpoint(layout.path(record[M.CHECKPOINT_PATH]))
        try:
            collect_archive(
                algo,
                partial,
                num_episodes=settings.archive_episodes,
                explore=settings.archive_explore,
                policy_index=index,
                keep_observations=settings.archive_keep_observations,
                member=member,
            )
        finally:
            algo.stop()
        storage.move(partial, final)
        summary = archive_summary(final)
        event, detail = (
            M.EVENT_ARCHIVE_COLLECTED,
            (
                f"{summary[M.ARCHIVE_NUM_EPISODES]} episodes, {summary[M.ARCHIVE_NUM_STATES]} states, "
                f"explore={settings.archive_explore}"
            ),
        )
    summary.pop(POLICY_INDEX)
    record[M.ARCHIVE_PATH] = archive_path("", index)
    record.update(summary)
    manifest.add_event(index, event, detail)
