"""Hand-built Navigation2D archives: one 2-state episode per final position (tests of landmark scoring,
the filter and DIPG)."""

from __future__ import annotations

import numpy as np

from rllib_sipo.archives.format import ArchiveMetadata, write_archive


def write_position_archive(path, final_positions, *, policy_index: int = 1, with_observations: bool = False) -> str:
    """Writes an archive whose episodes start at the origin and end at ``final_positions`` (features =
    the agent's (x, y)); ``with_observations`` adds (x, y, vx, vy)-like observation rows. Returns the path."""
    n = len(final_positions)
    positions = np.stack([np.zeros((n, 2)), np.asarray(final_positions)], axis=1).reshape(-1, 2)
    observations = [np.concatenate([p, [0.0, 0.0]]) for p in positions] if with_observations else None
    meta = ArchiveMetadata(
        feature_spec={"kind": "indices", "arg": [0, 1]},
        feature_dim=2,
        state_stack=1,
        env_id="Navigation2D",
        policy_index=policy_index,
        seed=0,
    )
    write_archive(
        str(path),
        features=positions.astype(np.float32),
        episode_ids=np.repeat(np.arange(n), 2),
        timesteps=np.tile([0, 1], n),
        rewards=np.zeros(2 * n),
        episode_returns=np.zeros(2 * n),
        is_last=np.tile([False, True], n),
        terminated=np.tile([False, True], n),
        metadata=meta,
        observations=observations,
    )
    return str(path)
