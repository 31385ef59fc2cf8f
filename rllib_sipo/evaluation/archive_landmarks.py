"""Which landmark a finished Navigation2D policy reaches, read from its archive (paper Table 1's count).

A policy's archive holds the states of its ``archive_episodes`` rollouts, with the raw observations
(whose first two entries are the agent's ``(x, y)``, App. C.1). An episode "ends on" landmark ``k`` when
its last position touches ``k`` (centre distance below ``agent_size + landmark_size``, the env's own
rule, up to float32 rounding); a policy's landmark is the one most of its episodes end on. The landmark benchmark and the
slow learning tests count distinct landmarks over a population this way, without restoring a policy.
"""

from __future__ import annotations

import numpy as np

from rllib_sipo.archives.format import read_archive
from rllib_sipo.envs.navigation import NO_LANDMARK, Navigation2D, touched_landmark

OBSERVATION_COLUMN = "observation"
"""The archive's optional column of raw observations (written by :mod:`rllib_sipo.archives.format`)."""
FLOAT32_TOLERANCE = 1e-6
"""Added to the touch distance: the archive stores float32 observations, while the env decided the
touch on float64 positions, so a touching final position can read up to ~1e-7 farther away."""


def archive_landmark_counts(archive_path: str, env: Navigation2D) -> np.ndarray:
    """How many of the archive's episodes end touching each landmark of ``env``: int64 ``(N_L + 1,)``,
    the last entry counting episodes that end on none."""
    archive = read_archive(archive_path)
    if OBSERVATION_COLUMN not in archive.table.column_names:
        raise ValueError(
            f"archive {archive_path!r} has no {OBSERVATION_COLUMN!r} column; rule: landmark counts need the "
            f"raw observations; fix: collect the archive with the package's collector, which stores them."
        )
    observations = archive.table.column(OBSERVATION_COLUMN).to_pylist()
    final = np.asarray([observations[i][:2] for i in np.flatnonzero(archive.final_state_mask())], dtype=np.float64)
    reached = [
        touched_landmark(position, env.landmark_positions, env.touch_distance + FLOAT32_TOLERANCE) for position in final
    ]
    reached = [env.num_landmarks if k == NO_LANDMARK else k for k in reached]
    return np.bincount(np.asarray(reached, dtype=np.int64), minlength=env.num_landmarks + 1)


def archive_main_landmark(archive_path: str, env: Navigation2D) -> int:
    """The landmark most of the archive's episodes end on, or ``-1`` when none ends on a landmark."""
    counts = archive_landmark_counts(archive_path, env)[:-1]
    return int(np.argmax(counts)) if counts.sum() else NO_LANDMARK
