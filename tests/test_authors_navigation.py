"""The side-by-side benchmark's reading of the authors' navigation script (benchmarks/authors_navigation.py).

The log lines are in the format of their ``iter_ppo`` evaluation (``logger.info(f"Eval Episode Return
..., Nearest landmark {nearest_landmark / ep_cnt}.")``, a numpy array of per-landmark fractions).
"""

from pathlib import Path

import pytest

from benchmarks.authors_navigation import authors_command, authors_landmarks

LOG = """\
2026-12-15 21:00:00,000 - pbt_vs_iter.py[line:101] - INFO: Epoch 80
2026-12-15 21:00:01,000 - pbt_vs_iter.py[line:906] - INFO: Eval Episode Return 0.0, Eval Episode Length 6.1, \
Eval Episode Cnt 0, Nearest landmark [0. 0. 1. 0.].
2026-12-15 21:00:02,000 - pbt_vs_iter.py[line:918] - INFO: Iteration 0 ends, agent final state [0.3 0.1]...
2026-12-15 21:05:01,000 - pbt_vs_iter.py[line:906] - INFO: Eval Episode Return 0.0, Eval Episode Length 9.0, \
Eval Episode Cnt 0, Nearest landmark [0.25 0.   0.   0.75].
2026-12-15 21:09:01,000 - pbt_vs_iter.py[line:906] - INFO: Eval Episode Return 0.0, Eval Episode Length 1000.0, \
Eval Episode Cnt 0, Nearest landmark [0. 0. 0. 0.].
"""


def test_each_policys_landmark_is_the_most_frequent_one_of_its_evaluation():
    assert authors_landmarks(LOG) == [2, 3, None]
    assert authors_landmarks("no evaluation yet") == []


def test_a_directory_without_the_authors_script_is_refused(tmp_path: Path):
    with pytest.raises(FileNotFoundError, match="garrett4wade/sipo"):
        authors_command("python", tmp_path, 0)
