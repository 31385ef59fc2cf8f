"""Runs the authors' navigation script from a fetched copy of their repository, for side-by-side timing.

The authors' SIPO repository (``github.com/garrett4wade/sipo``) trains the navigation population of
Sec. 4.1 with one file, ``scripts/pbt_vs_iter.py``: ``--paradigm iter`` trains 4 policies one after
another, 80 PPO epochs of 4000 env steps each (320k per policy), the final-state RBF/L2 constraint
against the earlier policies' final states. Nothing of it is copied here: :func:`authors_command`
builds a command that reads the script from the user's copy and executes it with the run-time
changes a CPU-only machine needs, none of which touches its training:

* ``device = torch.device("cuda")`` (its setting for ``iter``) becomes the CPU;
* the picture of the layout it draws before training is not drawn (its ``env.render()`` calls
  ``FigureCanvasAgg.tostring_rgb``, which matplotlib 3.10 removed), and ``cv2`` (OpenCV, imported only
  to write that picture) is a stand-in, so OpenCV need not be installed;
* ``sys.argv`` is ``--paradigm iter --seed S``.

:func:`authors_landmarks` reads the landmark each policy reaches from the script's log: after each
policy it evaluates the deterministic policy for 4000 steps and logs ``Nearest landmark [f_0 ...]``,
the fraction of evaluation episodes ending at each landmark; a policy's landmark is the largest.

    git clone https://github.com/garrett4wade/sipo /path/to/sipo   (or any copy of the repository)
    python benchmarks/throughput.py --part versus-authors --authors-repo /path/to/sipo
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path
from typing import List, Optional

SCRIPT = "scripts/pbt_vs_iter.py"
AUTHORS_STEPS_PER_POLICY = 80 * 4000  # the script's iter_ppo defaults: 80 epochs x 4000 steps
AUTHORS_POLICIES = 4  # its --n_landmarks default: one policy per landmark
LOG_FILE = "iter.txt"  # the script's log file for --paradigm iter (in its working directory)

_RUNNER = r"""
import sys, types
source = open(sys.argv[1]).read()
assert 'torch.device("cuda")' in source, "the script no longer selects its device as expected"
source = source.replace('torch.device("cuda")', 'torch.device("cpu")')
render = "    image = env.render()\n    cv2.imwrite(args.render_name, image)\n"
assert render in source, "the script no longer draws its layout as expected"
source = source.replace(render, "")
sys.modules["cv2"] = types.SimpleNamespace(imwrite=lambda *args, **kwargs: True)
sys.argv = [sys.argv[1], "--paradigm", "iter", "--seed", sys.argv[2]]
exec(compile(source, sys.argv[0], "exec"), {"__name__": "__main__", "__file__": sys.argv[0]})
"""


def authors_script(repo: Path) -> Path:
    """The script in a checkout of the authors' repository (clear error if it is not one)."""
    path = Path(repo) / SCRIPT
    if not path.is_file():
        raise FileNotFoundError(
            f"--authors-repo {repo}: {SCRIPT} is not there. Fix: pass a checkout of "
            "https://github.com/garrett4wade/sipo (git clone it, or `git --git-dir MIRROR worktree add DIR`)."
        )
    return path


def authors_command(python: str, repo: Path, seed: int) -> List[str]:
    """``python -c RUNNER SCRIPT SEED``: the authors' script, as described in the module docstring."""
    return [python, "-c", _RUNNER, str(authors_script(repo)), str(seed)]


def authors_landmarks(log_text: str) -> List[Optional[int]]:
    """The landmark each trained policy reaches, from the evaluation lines of the script's log (in order)."""
    found = []
    for match in re.finditer(r"Eval Episode Return.*?Nearest landmark \[([^\]]*)\]", log_text):
        fractions = [float(x) for x in match.group(1).split()]
        found.append(int(max(range(len(fractions)), key=fractions.__getitem__)) if max(fractions) > 0 else None)
    return found


def start_authors(python: str, repo: Path, seed: int, workdir: Path, cpu: Optional[int]) -> subprocess.Popen:
    """Starts the authors' script in ``workdir`` (its logs and trajectories go there), pinned to ``cpu``."""
    command = authors_command(python, repo, seed)
    if cpu is not None:
        command = ["taskset", "-c", str(cpu), *command]
    workdir.mkdir(parents=True, exist_ok=True)
    with open(workdir / "output.txt", "w") as output:  # its console log (the same lines as LOG_FILE, INFO)
        return subprocess.Popen(command, cwd=workdir, stdout=output, stderr=subprocess.STDOUT)
