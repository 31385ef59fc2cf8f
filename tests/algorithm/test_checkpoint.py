"""save_to_path / from_checkpoint restore SIPO's state exactly: multipliers, WD critics and their
optimizer, normalization bounds and the archive heads' value statistics."""

import torch
from ray.rllib.algorithms.algorithm import Algorithm
from ray.rllib.core import DEFAULT_MODULE_ID

from rllib_sipo import SIPO
from rllib_sipo.algorithm import constants as C
from tests.tiny import tiny_config


def _sipo_state(algo):
    learner = algo.learner_group._learner
    module = learner.module[DEFAULT_MODULE_ID].unwrapped()
    module_state = {k: v.clone() for k, v in module.state_dict().items()}
    optimizer = learner.get_optimizer(DEFAULT_MODULE_ID, C.WD_OPTIMIZER_NAME).state_dict()
    return module_state, optimizer


def test_restore_is_exact(two_archives, tmp_path):
    algo = tiny_config(diversity_measure="wd", delta=1e6, archives=two_archives, multiplier_lr=1e-7).build_algo()
    try:
        for _ in range(2):
            algo.train()
        module_state, optimizer_state = _sipo_state(algo)
        checkpoint = algo.save_to_path(str(tmp_path / "ckpt"))
        iteration = algo.training_iteration
    finally:
        algo.stop()

    # The things SIPO adds are really there and really trained.
    lambdas = module_state[C.MODULE_LAMBDAS]
    assert lambdas.shape == (2,) and torch.all(lambdas > 0)
    assert module_state[C.MODULE_FEATURE_HIGH].shape == (8,)
    assert torch.all(module_state[C.MODULE_FEATURE_HIGH] >= module_state[C.MODULE_FEATURE_LOW])
    assert module_state[C.MODULE_VALUE_DEBIAS].item() > 0
    critic_keys = [k for k in module_state if k.startswith(C.MODULE_WD_CRITICS)]
    assert critic_keys and optimizer_state["state"], "WD critics and their RMSprop state must exist"

    restored = Algorithm.from_checkpoint(checkpoint)
    try:
        assert isinstance(restored, SIPO)
        assert restored.training_iteration == iteration
        new_module_state, new_optimizer_state = _sipo_state(restored)
        assert new_module_state.keys() == module_state.keys()
        for key, value in module_state.items():
            torch.testing.assert_close(new_module_state[key], value, rtol=0, atol=0, msg=key)
        for param_id, state in optimizer_state["state"].items():
            for name, value in state.items():
                torch.testing.assert_close(new_optimizer_state["state"][param_id][name], value, rtol=0, atol=0)
        result = restored.train()  # and it keeps training from there
        assert result["sipo"]["lambda_1"] >= lambdas[0].item()
    finally:
        restored.stop()


def test_moved_archives_fail_clearly_and_restore_with_new_paths(two_archives, tmp_path):
    """A checkpoint whose archives moved: a clear error with the fix, and the fix restores exactly."""
    import shutil

    import pytest

    from rllib_sipo.evaluation.rollouts import checkpoint_config

    originals = []
    for i, path in enumerate(two_archives):
        copy = tmp_path / f"original_{i}.parquet"
        shutil.copy(path, copy)
        originals.append(str(copy))
    algo = tiny_config(diversity_measure="wd", delta=1.0, archives=originals).build_algo()
    try:
        algo.train()
        module_state, _ = _sipo_state(algo)
        checkpoint = algo.save_to_path(str(tmp_path / "ckpt"))
    finally:
        algo.stop()
    moved = []
    for i, path in enumerate(originals):
        moved.append(str(tmp_path / f"moved_{i}.parquet"))
        shutil.move(path, moved[-1])

    with pytest.raises(FileNotFoundError, match=r"checkpoint_config\(checkpoint, archives="):
        Algorithm.from_checkpoint(checkpoint)

    restored = checkpoint_config(checkpoint, archives=moved).build_algo()
    try:
        restored.restore_from_path(checkpoint)
        new_state, _ = _sipo_state(restored)
        for key, value in module_state.items():
            torch.testing.assert_close(new_state[key], value, rtol=0, atol=0, msg=key)
        restored.train()
    finally:
        restored.stop()
