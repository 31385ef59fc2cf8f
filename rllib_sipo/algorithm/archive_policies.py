"""``ArchivePolicies``: the archived policies' RLModules on one learner, for action-based measures.

SIPO's own measures compare states with the archives' states; the action-based measure of the CE ablation
(paper Sec. 6.3, App. D.4) and of RSPO (Zhou et al. 2022) asks each archived policy ``pi_j`` how likely
the new policy's action was: ``-log pi_j(a_t | s_t)`` (:mod:`rllib_sipo.diversity.action_novelty`).
That needs ``pi_j`` itself, which the archive file does not hold; the setting
``archive_policy_checkpoints`` names, for each archive, the final Algorithm checkpoint of the policy
that wrote it (the population driver fills it from the manifest's ``checkpoint_path`` records).

Each archived module is read from ``<checkpoint>/learner_group/learner/rl_module/<module_id>`` the first
time a batch of that module id needs it (so a multi-agent policy loads only the modules it uses), put on
the learner's device in eval mode with gradients off, and never trained or synced. It sees the
observations exactly as the episodes hold them (what the current module's learner sees). Stateful
(recurrent) archived modules are refused: an episode chunk that starts mid-episode has no hidden state
for them.
"""

from __future__ import annotations

from typing import Dict, List, Sequence, Tuple

import numpy as np
import torch
from ray.rllib.core import COMPONENT_LEARNER, COMPONENT_LEARNER_GROUP, COMPONENT_RL_MODULE
from ray.rllib.core.columns import Columns
from ray.rllib.core.distribution.torch.torch_distribution import TorchCategorical, TorchDiagGaussian
from ray.rllib.core.rl_module.rl_module import RLModule

from rllib_sipo.archives import storage
from rllib_sipo.diversity.action_novelty import ACTION_NOVELTY_FORMS, nll_novelty, rspo_gaussian_novelty


def archived_module_path(checkpoint: str, module_id: str) -> str:
    """Where an Algorithm checkpoint keeps the RLModule ``module_id``."""
    return storage.join(checkpoint, COMPONENT_LEARNER_GROUP, COMPONENT_LEARNER, COMPONENT_RL_MODULE, module_id)


def load_archived_module(checkpoint: str, module_id: str, device) -> RLModule:
    """The frozen RLModule ``module_id`` of an Algorithm checkpoint, on ``device``."""
    path = archived_module_path(checkpoint, module_id)
    if not storage.exists(path):
        raise FileNotFoundError(
            f"archive_policy_checkpoints: {checkpoint!r} holds no RLModule {module_id!r} (looked for {path}). "
            "Fix: name the final Algorithm checkpoint of the policy that wrote the archive (population.json's "
            "checkpoint_path of that policy), trained with the same module ids."
        )
    filesystem, inner = storage.filesystem_and_path(path)
    module = RLModule.from_checkpoint(inner, filesystem=filesystem)
    if module.is_stateful():
        raise ValueError(
            f"archive_policy_checkpoints: the archived module {module_id!r} of {checkpoint} is recurrent; the "
            "action-based measure (diversity_measure='ce') needs stateless archived policies (an episode chunk "
            "that starts mid-episode has no hidden state for them). Fix: train the population with an MLP model."
        )
    module = module.to(device)
    module.eval()
    for parameter in module.parameters():
        parameter.requires_grad_(False)
    return module


class ArchivePolicies:
    """The archived policies ``pi_1..pi_K`` of one learner, loaded lazily per module id."""

    def __init__(self, checkpoints: Sequence[str], device, *, form: str = "nll"):
        if not checkpoints:
            raise ValueError("ArchivePolicies needs at least one archived policy checkpoint.")
        if form not in ACTION_NOVELTY_FORMS:
            raise ValueError(f"action_novelty_form={form!r}; choose one of {ACTION_NOVELTY_FORMS}.")
        self.checkpoints = list(checkpoints)
        self.device = device
        self.form = form
        self._modules: Dict[str, List[RLModule]] = {}

    @property
    def num_archives(self) -> int:
        return len(self.checkpoints)

    def modules(self, module_id: str) -> List[RLModule]:
        """The archived modules of ``module_id``, one per archive (loaded on first use)."""
        if module_id not in self._modules:
            self._modules[module_id] = [load_archived_module(c, module_id, self.device) for c in self.checkpoints]
        return self._modules[module_id]

    def novelty(self, module_id: str, observations: np.ndarray, actions: np.ndarray) -> torch.Tensor:
        """``(N, K)``: the novelty of each ``(s_t, a_t)`` row against every archived policy (``form``)."""
        obs = torch.as_tensor(np.asarray(observations), device=self.device)
        columns = []
        with torch.no_grad():
            for module in self.modules(module_id):
                columns.append(self._novelty_under(module, obs, actions))
        return torch.stack(columns, dim=-1) if columns else obs.new_zeros((len(obs), 0))

    def _novelty_under(self, module: RLModule, obs: torch.Tensor, actions: np.ndarray) -> torch.Tensor:
        logits = module.forward_inference({Columns.OBS: obs})[Columns.ACTION_DIST_INPUTS]
        dist = module.get_train_action_dist_cls().from_logits(logits)
        acts = torch.as_tensor(np.asarray(actions), device=self.device)
        if self.form == "rspo" and not isinstance(dist, TorchCategorical):
            if not isinstance(dist, TorchDiagGaussian):
                raise ValueError(
                    f"action_novelty_form='rspo' is defined for categorical and diagonal-Gaussian actions, not "
                    f"{type(dist).__name__}. Fix: action_novelty_form='nll'."
                )
            return rspo_gaussian_novelty(acts.to(logits.dtype), dist.to_deterministic().sample())
        return nll_novelty(dist.logp(acts))


def episode_observations_and_actions(chunks) -> Tuple[np.ndarray, np.ndarray]:
    """The ``(s_t, a_t)`` of every real step of single-agent episode chunks laid end to end.

    Each chunk already holds the artificial extra timestep of ``AddOneTsToEpisodesAndTruncate``
    (``len(chunk) = T + 1``); its ``T`` real steps are rows ``0..T-1``.
    """
    observations, actions = [], []
    for chunk in chunks:
        steps = len(chunk) - 1
        observations.append(np.asarray(chunk.get_observations(slice(0, steps))))
        actions.append(np.asarray(chunk.get_actions(slice(0, steps))))
    return np.concatenate(observations), np.concatenate(actions)
