"""``benchmarks/gpu_check.py``: the prepared GPU check refuses to pretend where no CUDA device is visible.

The check itself needs a GPU (it is run where one is lent, see docs/results/performance.md); here only its
refusal and its CPU half's table are tested, the latter on a budget of a few thousand steps (slow).
"""

from __future__ import annotations

import pytest
import torch

from benchmarks import gpu_check


@pytest.mark.skipif(torch.cuda.is_available(), reason="a CUDA device is visible: the check would run")
def test_cuda_without_a_device_exits_2_with_the_reason(capsys, tmp_path):
    assert gpu_check.main(["--devices", "cuda", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "torch sees no CUDA device" in err and "--devices cpu" in err
    assert not any(tmp_path.iterdir())  # nothing trained, nothing written


@pytest.mark.slow
def test_the_cpu_half_reports_where_policy_2_computed(tmp_path, capsys):
    assert gpu_check.main(["--devices", "cpu", "--steps", "6000", "--out", str(tmp_path)]) == 0
    table = (tmp_path / "gpu_check.md").read_text()
    assert "| cpu | 4 | 0 |" in table and "| cpu | cpu |" in table  # learner and archived states on the CPU
