"""``ArchiveStates``: the archive side of SIPO's training state on one learner (Alg. 1 line 1, ``X``).

One object per learner, built once in ``SIPOTorchLearner.build`` and held by both users of the
archives, so both see the same states in the same normalized space and the normalized copies exist
once:

* the ``IntrinsicRewards`` connector piece scores the sampled states against them (Eq. 7, 8);
* the learner's SIPO-WD critic loss draws archive states for each critic's dual objective (Eq. 8,
  Alg. 1 line 25).

What it holds:

* the archives' states, one raw ``(N_j, D)`` float32 tensor per archive j on the learner's device:
  subsampled uniformly to ``archive_max_states`` with the config's seed, and only the episodes'
  final states with ``intrinsic_reward_at="episode_end"`` (otherwise without the states of the first
  ``archive_start_fraction`` of an average episode);
* the min-max feature bounds ``(low, high)``: ``feature_bounds`` if given, else over *all* states of
  all archives (before subsampling; the authors' code normalizes to [-1, 1]). :meth:`install`
  writes them into each SIPO module's buffers, where they are checkpointed and restored with the
  module; every normalization here reads them back from the module, so a restored module's bounds
  are the ones used;
* the normalized archives per module id, recomputed only when that module's bounds change (e.g.
  after a checkpoint restore), never per training step.
"""

from __future__ import annotations

from typing import Any, Dict, List, Sequence, Tuple

import numpy as np
import torch

from rllib_sipo.archives.format import read_archive
from rllib_sipo.diversity.episode_diversity import episode_start_mask
from rllib_sipo.diversity.features import minmax_bounds, minmax_normalize


def load_archive_states(config) -> Tuple[List[np.ndarray], np.ndarray, np.ndarray]:
    """The archives' states as used for rewards, plus the (low, high) normalization bounds.

    Reads every archive of ``config.archives``; see the module docstring for the subsampling and
    the bounds.
    """
    rng = np.random.default_rng(config.seed if config.seed is not None else 0)
    full, used = [], []
    for path in config.archives:
        archive = read_archive(path)
        features = archive.features
        full.append(features)
        if config.intrinsic_reward_at == "episode_end":
            features = features[archive.final_state_mask()]
        elif config.archive_start_fraction:
            # Every policy starts in the same states: drop them (the authors' warmup_fraction).
            table = archive.table
            ids, steps = (table.column(name).to_numpy() for name in ("episode_id", "timestep"))
            features = features[episode_start_mask(ids, steps, config.archive_start_fraction)]
        cap = config.archive_max_states
        if cap is not None and len(features) > cap:
            features = features[np.sort(rng.choice(len(features), size=cap, replace=False))]
        used.append(features)
    if config.feature_bounds is not None:
        low, high = (np.asarray(b, dtype=np.float32) for b in config.feature_bounds)
    else:
        low, high = minmax_bounds(full)
    return used, low, high


class FeatureSpace:
    """The min-max feature bounds of a learner's archives: written into each SIPO module (:meth:`install`,
    checkpointed with it) and read back from the module by :meth:`normalize`."""

    def __init__(self, low: np.ndarray, high: np.ndarray, *, normalize: bool):
        """``low``/``high``: ``(D,)`` bounds; ``normalize``: ``feature_normalization == "minmax"``."""
        self.low = np.asarray(low, dtype=np.float32)
        self.high = np.asarray(high, dtype=np.float32)
        self.normalize_features = normalize

    @property
    def feature_dim(self) -> int:
        """Dimension D of one (stacked) feature vector."""
        return len(self.low)

    def install(self, module) -> None:
        """Writes the bounds into a SIPO module's (checkpointed) buffers."""
        module.set_feature_bounds(self.low, self.high)

    def normalize(self, states: torch.Tensor, module) -> torch.Tensor:
        """``states`` ``(..., D)`` in the module's normalized feature space (unchanged without "minmax")."""
        return minmax_normalize(states, *module.feature_bounds) if self.normalize_features else states


class ArchiveStates(FeatureSpace):
    """The archives one learner scores against, and their normalized copies per module."""

    def __init__(self, states: Sequence[torch.Tensor], low: np.ndarray, high: np.ndarray, *, normalize: bool):
        """``states``: one raw ``(N_j, D)`` tensor per archive (on the learner's device);
        ``low``/``high``: ``(D,)`` bounds; ``normalize``: ``feature_normalization == "minmax"``."""
        if not states:
            raise ValueError("ArchiveStates needs at least one archive (with none, SIPO is plain PPO).")
        super().__init__(low, high, normalize=normalize)
        self.states = list(states)
        self._normalized: Dict[Any, Tuple[torch.Tensor, torch.Tensor, List[torch.Tensor]]] = {}

    @classmethod
    def from_config(cls, config, device) -> "ArchiveStates":
        """Reads ``config.archives`` (see :func:`load_archive_states`) onto ``device``."""
        used, low, high = load_archive_states(config)
        return cls(
            [torch.from_numpy(a).to(device) for a in used],
            low,
            high,
            normalize=config.feature_normalization == "minmax",
        )

    @property
    def num_archives(self) -> int:
        return len(self.states)

    def normalized(self, module_id, module) -> List[torch.Tensor]:
        """Every archive in the module's normalized feature space (cached per module id and bounds)."""
        if not self.normalize_features:
            return self.states
        low, high = module.feature_bounds
        cached = self._normalized.get(module_id)
        if cached is None or not (torch.equal(cached[0], low) and torch.equal(cached[1], high)):
            cached = (low.clone(), high.clone(), [minmax_normalize(a, low, high) for a in self.states])
            self._normalized[module_id] = cached
        return cached[2]

    def sample(self, module_id, module, count: int, fallback=None) -> torch.Tensor:
        """``(K, count, D)``: ``count`` normalized states drawn uniformly with replacement from each
        archive (torch's global RNG, on the archives' device), for the WD critics' loss. ``fallback``
        (the policy's own states, for an empty archive) is never needed here: archive files are never
        empty (:class:`~rllib_sipo.algorithm.joint_population.PeerStates` can be)."""
        archives = self.normalized(module_id, module)
        return torch.stack([a[torch.randint(len(a), (count,), device=a.device)] for a in archives])
