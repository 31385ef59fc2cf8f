"""What the README and docs/ show a user works as written.

- The README's Python example runs as written (a new user's first contact with the API).
- Every shell command they show (each line of a ``bash`` block, and each command in an inline code
  span, such as the benchmark commands of the Results section) is either run here or listed in
  :data:`EXCUSED` with the reason it cannot run in CI. A command added to the docs and in neither list
  fails :func:`test_every_documented_command_is_run_here_or_excused`, and so does a listed one the docs
  no longer show.
- Commands that train for minutes or hours run here with a small budget: the same command with its
  ``--stop`` replaced by :data:`SMOKE_STOP`, ``--num-policies`` by :data:`SMOKE_POLICIES` and
  :data:`tests.tiny.TINY_TRAINING` merged into its ``--config`` (``rllib-sipo train``), ``--episodes``
  :data:`SMOKE_EPISODES` (``rllib-sipo evaluate``), or the benchmark's own size options (:data:`BENCHMARK_SMOKE_ARGS`, appended: argparse keeps the last
  value). The benchmark smoke runs take a minute or more each on 2 cores, and the guide's baseline
  populations (:data:`SLOW_GUIDE_COMMANDS`) about 40 s: they are marked ``slow`` (``pytest -m slow``); every
  other command, the README's and Getting started's all included, runs in the default suite.
  They run in the order the docs show them, all in one scratch directory that is also ``$HOME`` (so
  ``~/ray_results`` lands there), with ``tuned_examples/`` and ``benchmarks/`` linked in.

How these tests were seen to fail: a documented command with a wrong option (``--stops``) fails its run;
deleting a command from :data:`RUN_HERE` fails the classification test; the README's old no-file command
(no ``--stop``) exits 2 here; ``benchmarks/intrinsic_reward.py`` failed when it still loaded the
pre-layout ``rllib_sipo/diversity.py`` by path.
"""

from __future__ import annotations

import configparser
import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from tests.tiny import TINY_TRAINING

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
GETTING_STARTED = REPO / "docs" / "getting-started.md"
DOCS = [README, *sorted(p for p in (REPO / "docs").rglob("*.md") if "_build" not in p.relative_to(REPO).parts)]
#: What a command in an inline code span starts with (prose names commands in code spans too).
COMMAND_WORDS = ("python", "rllib-sipo", "pip", "pytest", "apt-get", "jupyter", "tensorboard")
TIMEOUT_S = 600

SMOKE_STOP = {"num_env_steps_sampled_lifetime": 200}
"""Replaces the ``--stop`` of every documented ``rllib-sipo train``: one tiny iteration per policy."""
SMOKE_POLICIES = "2"
"""The ``--num-policies`` of every documented ``rllib-sipo train`` (the documented ones ask for 2 to 4)
but PBT's and SMERL's, whose members (latents) train jointly in one trial and must number ``num_policies``: policy 2 trains
against archive 1, which exercises each option's mechanism; every further policy only adds its
start-up time (about 20 s on 2 cores)."""
SMOKE_EPISODES = "2"
"""Replaces the ``--episodes`` of every documented ``rllib-sipo evaluate``."""

OWN_ENV_COMMAND = (
    "rllib-sipo train --env my_envs:MyCartPole-v0 --num-policies 3 --storage-path runs "
    "--stop '{\"num_env_steps_sampled_lifetime\": 50000}' "
    '--config \'{"num_env_runners": 0, "diversity_features": [0], "delta": "auto"}\''
)
"""The README's own-environment command: an env of the user's module (``my_envs.py``, written into the
scratch directory from the README's block) in gymnasium's ``module:EnvId`` form, with ``delta: auto``."""
SMOKE_STOP_FOR = {OWN_ENV_COMMAND: {"num_env_steps_sampled_lifetime": 1000}}
"""A larger smoke ``--stop`` where one iteration is not enough: ``alpha: auto`` (filled in by ``delta:
auto``) balances against policy 1's return gain, which one iteration does not show."""

BENCHMARK_SMOKE_ARGS = {
    "benchmarks/landmarks.py": [
        *("--landmarks", "4", "--seeds", "0", "--methods", "rbf", "--steps", "200", "--archive-episodes", "3")
    ],
    "benchmarks/landmark_probe.py": ["--iterations", "1"],
    "benchmarks/overhead.py": [
        *("--rounds", "1", "--ks", "0", "1", "--measures", "rbf"),
        *("--batch", "400", "--minibatch", "200", "--epochs", "1", "--archive-states", "512"),
    ],
    "benchmarks/throughput.py": ["--rounds", "1"],
    "benchmarks/throughput.py --part multi-agent-training": ["--iterations", "1"],
    "benchmarks/intrinsic_reward.py": ["--device", "cpu", "--rounds", "1"],
    "benchmarks/intrinsic_reward.py --part scaling": [
        *("--device", "cpu", "--rounds", "1", "--archive-sizes", "1000", "--dims", "8", "--coreset-sizes", "64")
    ],
    "benchmarks/state_emd.py": ["--sizes", "40x50", "--before-max", "50"],
    "benchmarks/chaos.py": ["--trials", "1"],
    "benchmarks/scaling.py": ["--rounds", "1", "--batch", "400", "--epochs", "1", "--steps", "200"],
    "benchmarks/compare.py": [
        *("--tasks", "navigation", "cooperative", "--methods", "fix-l", "filter", "dipg", "ce", "rspo", "pbt"),
        *("--seeds", "0", "--policies", "2", "--steps", "200", "--batch", "200", "--out", "runs/compare-smoke"),
    ],
}
"""Size options appended to a documented benchmark command (the same script, a tiny budget); a key
``"<script> --part <part>"`` is used for that part of a script before the script's own key."""

RUN_HERE = [
    "rllib-sipo train file tuned_examples/navigation_quick.yaml",
    "rllib-sipo evaluate ~/ray_results/navigation-quick",
    "python -m rllib_sipo",
    (
        "rllib-sipo train file tuned_examples/navigation_4_rbf.yaml --num-policies 2 --storage-path runs "
        "--stop '{\"num_env_steps_sampled_lifetime\": 80000}' --config '{\"delta\": 2.0}'"
    ),
    (
        "rllib-sipo train --env Navigation2D --num-policies 2 --storage-path runs "
        "--stop '{\"num_env_steps_sampled_lifetime\": 20000}' "
        '--config \'{"num_env_runners": 0, "delta": 1.5, "diversity_features": [0, 1]}\''
    ),
    "rllib-sipo summary runs/navigation-4-rbf",
    "rllib-sipo evaluate runs/sipo-Navigation2D --episodes 20",
    OWN_ENV_COMMAND,
    "rllib-sipo train file tuned_examples/navigation_4_ce.yaml",
    "rllib-sipo train file tuned_examples/navigation_4_rspo.yaml",
    "rllib-sipo train file tuned_examples/navigation_4_pbt.yaml",
    "rllib-sipo train file tuned_examples/navigation_4_dvd.yaml",
    "rllib-sipo train file tuned_examples/navigation_4_smerl.yaml",
    "rllib-sipo evaluate RUN_DIR [--episodes N] [--explore]",
    "OMP_NUM_THREADS=1 python benchmarks/chaos.py --trials 20 --seed 0",
    "OMP_NUM_THREADS=1 python benchmarks/compare.py --out runs/compare",
    (
        "OMP_NUM_THREADS=1 python benchmarks/compare.py --tasks navigation --seeds 0 1 2 3 4 5 "
        "--methods fix-l filter dipg ce rspo pbt --out runs/compare"
    ),
    (
        "python benchmarks/compare.py --tasks cooperative --methods rspo --seeds 0 --policies 2 --steps 8000 "
        "--out runs/rspo-delta"
    ),
    "OMP_NUM_THREADS=1 python benchmarks/compare.py --tasks cooperative --seeds 0 1 --out runs/compare",
    "python benchmarks/intrinsic_reward.py --part scaling",
    "OMP_NUM_THREADS=1 python benchmarks/landmarks.py --landmarks 4 --methods rbf-step rbf-step-coreset --out runs/parity",
    (
        "OMP_NUM_THREADS=1 python benchmarks/landmarks.py --landmarks 5 --methods rbf-step rbf-step-coreset "
        "--archive-episodes 500 --out runs/parity5"
    ),
    "python benchmarks/gridworld_measures.py",
    "OMP_NUM_THREADS=1 python benchmarks/landmarks.py --landmarks 4 --out runs/landmarks",
    "python benchmarks/landmarks.py --out runs/landmarks",
    (
        "OMP_NUM_THREADS=1 python benchmarks/landmarks.py --landmarks 4 --methods wd-restart --seeds 6 7 8 9 10 11 "
        "--out runs/landmarks"
    ),
    (
        "OMP_NUM_THREADS=1 python benchmarks/landmarks.py --landmarks 4 --methods wd wd-restart "
        "--seeds 12 13 14 15 16 17 --out runs/landmarks"
    ),
    "OMP_NUM_THREADS=1 python benchmarks/landmarks.py --landmarks 4 --methods rbf --auto --out runs/landmarks",
    "OMP_NUM_THREADS=1 python benchmarks/landmark_probe.py runs/landmarks/nl4/rbf/seed0 --policy 4",
    "OMP_NUM_THREADS=1 python benchmarks/overhead.py --rounds 5",
    "OMP_NUM_THREADS=1 python benchmarks/throughput.py --part episodes --rounds 5",
    "OMP_NUM_THREADS=1 python benchmarks/throughput.py --part settings",
    "OMP_NUM_THREADS=1 python benchmarks/throughput.py --part multi-agent --rounds 5",
    "OMP_NUM_THREADS=1 python benchmarks/throughput.py --part multi-agent-training --iterations 25",
    "python benchmarks/intrinsic_reward.py --quick",
    "OMP_NUM_THREADS=1 python benchmarks/state_emd.py",
    "OMP_NUM_THREADS=1 python benchmarks/scaling.py",
]
"""Documented commands this module runs, in the order the docs show them (later ones read what
earlier ones wrote: ``evaluate`` a trained run directory)."""

SYNOPSIS = {
    # A synopsis with placeholders, run with the placeholders filled in.
    "rllib-sipo evaluate RUN_DIR [--episodes N] [--explore]": (
        "rllib-sipo evaluate ~/ray_results/navigation-quick --episodes 2 --explore"
    ),
    # The module form of the command alone prints its usage; run it with --help.
    "python -m rllib_sipo": "python -m rllib_sipo --help",
}

EXCUSED = {
    "pip install torch": "installs a package from the network; .ci/run installs torch the same way",
    "pip install -e .": 'installs this package; .ci/run runs `pip install -e ".[test]"`, which does it too',
    'pip install -e ".[test]"': "installs this package; .ci/run runs exactly this line (checked below)",
    "pytest": "the test suite itself; .ci/run runs exactly this line (checked below)",
    "pytest -m slow": "the slow learning tests (tens of minutes of training); the marker is checked below",
    (
        "OMP_NUM_THREADS=1 python benchmarks/compare.py --tasks navigation --methods smerl dvd --seeds 0 1 2 3 "
        "--out runs/compare_new"
    ): (
        "trains 8 populations (about an hour of one core); tests/algorithm/test_smerl.py and tests/baselines/"
        "test_dvd.py train both methods under the driver; the documented compare.py commands run here on a smoke budget"
    ),
    "python benchmarks/results_record.py": (
        "rewrites the repository's generated results tables from their data files; tests/test_results_record.py "
        "checks each committed one equals that rendering"
    ),
    "python benchmarks/gpu_check.py": "needs a CUDA device; its refusal without one is tests/test_gpu_check.py",
    'pip install "rllib-sipo[mujoco]"': "installs MuJoCo from the network; the extra is checked below",
    'pip install --no-build-isolation -e ".[football]"': (
        "builds gfootball from source (~30 min, Debian build packages); the extra is checked below"
    ),
    "pip install --no-build-isolation gfootball==2.10.2 gym==0.25.2 six": (
        "builds gfootball from source; the same pins as the football extra (checked below)"
    ),
    "pip install psutil setuptools wheel": "the gfootball build's prerequisites, from the network",
    (
        "apt-get install -y libsdl2-dev libsdl2-image-dev libsdl2-ttf-dev libsdl2-gfx-dev libboost-thread-dev "
        "libboost-system-dev libboost-filesystem-dev libboost-python-dev libgl1-mesa-dev libegl-dev"
    ): "system packages for the gfootball build (root, network)",
    "rllib-sipo train file tuned_examples/football_3v1_wd.yaml": "needs gfootball; the smoke run below covers it",
    "rllib-sipo train file tuned_examples/football_3v1_rbf.yaml": "needs gfootball (not installable in CI)",
    "rllib-sipo train file tuned_examples/football_counterattack_wd.yaml": "needs gfootball (not installable in CI)",
    "rllib-sipo train file tuned_examples/football_corner_wd.yaml": "needs gfootball (not installable in CI)",
    (
        "rllib-sipo train file tuned_examples/football_3v1_wd.yaml --num-policies 2 --storage-path /tmp/fb "
        "--stop '{\"num_env_steps_sampled_lifetime\": 1200}' "
        '--config \'{"num_env_runners": 0, "train_batch_size_per_learner": 400, "minibatch_size": 200}\''
    ): "needs gfootball; tests/envs/test_football.py runs the same short training when it is installed",
    "OMP_NUM_THREADS=1 python benchmarks/football_speed.py": "needs gfootball (not installable in CI)",
    "python -m pytest -q tests/envs/test_football.py": "part of the default suite (checked below that it exists)",
    "tensorboard --logdir RUN_DIR": (
        "a server that runs until stopped; tests/population/test_driver.py reads the run directory's event "
        "files with TensorBoard's own loader and checks one run per policy"
    ),
    **{
        command: (
            "docs/cluster.md: starts, uses and stops a Ray cluster (`ray stop` stops every Ray process of the "
            "machine); tests/test_cluster_docs.py runs the page's commands in order inside a private PID namespace"
        )
        for command in (
            "ray get-auth-token --generate > /dev/null",
            "ray start --head --port 6379 --num-cpus 2 --include-dashboard false --disable-usage-stats",
            (
                "ray start --address 127.0.0.1:6379 --num-cpus 2 --resources '{\"env_runner_node\": 2}' "
                "--disable-usage-stats"
            ),
            "ray status --address 127.0.0.1:6379",
            (
                "rllib-sipo train file tuned_examples/navigation_quick.yaml --ray-address 127.0.0.1:6379 "
                '--storage-path /tmp/sipo-cluster --config \'{"num_env_runners": 2, '
                '"custom_resources_per_env_runner": {"env_runner_node": 1}}\''
            ),
            "rllib-sipo summary /tmp/sipo-cluster/navigation-quick",
            (
                "rllib-sipo train file tuned_examples/navigation_sweep.yaml --ray-address 127.0.0.1:6379 "
                "--storage-path /tmp/sipo-cluster --max-concurrent 4"
            ),
            "rllib-sipo summary /tmp/sipo-cluster/navigation-sweep",
            "ray stop",
        )
    },
    ("OMP_NUM_THREADS=1 jupyter execute --inplace notebooks/quickstart.ipynb notebooks/diversity_measures.ipynb"): (
        "rewrites the committed notebooks at their learning budget (minutes); tests/test_notebooks.py checks "
        "those outputs and executes both notebooks again at a tiny budget"
    ),
    "python benchmarks/own_envs.py --task minigrid-empty8 --methods ppo rbf --seeds 0 1 2 3": (
        "trains 8 populations (about 80 minutes on 2 cores); tests/population/test_auto_calibration.py runs the "
        "same delta: auto / alpha: auto path through the driver on a tiny population"
    ),
    "python benchmarks/own_envs.py --task pointmaze-3routes --methods ppo rbf --seeds 0": (
        "trains 2 PointMaze populations (about 25 minutes on 2 cores); tests/test_own_envs_benchmark.py checks the "
        "task's route rule and its wrapper, tests/population/test_feature_scale.py the feature scale it needs"
    ),
    "python benchmarks/own_envs.py --task cartpole-hold --methods ppo rbf --seeds 0": (
        "trains 2 CartPole populations (about 50 minutes each on 2 shared cores); tests/test_own_envs_benchmark.py "
        "checks the task's rule for where the cart is held"
    ),
    "python benchmarks/cartpole_scripted.py --run-dir runs/own_cart/cartpole-hold/rbf/default/seed0": (
        "reads a finished CartPole population of the line above; the scores are the package's RBF reward, "
        "checked against brute force in tests/diversity/"
    ),
    "python benchmarks/own_envs.py --task cartpole-hold --methods rbf --seeds 1 2 --out runs/own_cart_z": (
        "trains 2 CartPole populations (about 15 minutes each on 2 shared cores); tests/test_own_envs_benchmark.py "
        "checks the task's rule for where the cart is held"
    ),
    "python benchmarks/own_envs.py --task cartpole-hold --methods rbf ppo --seeds 0": (
        "trains 2 CartPole populations at 300k env steps per policy (about 20 minutes each on 2 shared cores); "
        "tests/test_own_envs_benchmark.py checks the task's rule for where the cart is held"
    ),
    (
        "python benchmarks/own_envs_table.py runs/own400d runs/empty8d runs/empty8e runs/empty8 runs/maze runs/cart300 "
        "runs/wd_far runs/cart_worst runs/cart_def runs/maze_wd runs/cart_ppo2 runs/cart_ppo3 runs/maze_wd_exact "
        "runs/maze_wd_exact_a runs/maze_wd_stack1 runs/maze_wd_stack1b --exclude own_cart cart300:rbf"
    ): (
        "gathers the rows of populations trained by own_envs.py (hours on 2 cores) into the committed data file; "
        "tests/test_own_envs_benchmark.py checks the merge, the rendering and that the page is the data's rendering"
    ),
    "OMP_NUM_THREADS=1 python benchmarks/landmarks.py --landmarks 4 --seeds 0 1 --out runs/landmarks_eq": (
        "trains six 4-policy navigation populations (about 40 minutes on one of 2 shared cores); the documented "
        "landmarks.py smoke run (pytest -m slow) runs the same script"
    ),
    "python benchmarks/landmarks.py --landmarks 4 --methods rbf-auto --seeds 0 --out runs/landmarks_dj": (
        "trains one 4-policy navigation population (about 18 minutes on 2 shared cores); the documented "
        "landmarks.py smoke run (pytest -m slow) runs the same script"
    ),
    "python -m benchmarks.calib_research --task pointmaze-3routes --summarize --out runs/calib400": (
        "tabulates the experiments that the page's calib_research commands wrote under runs/calib400 (each trains "
        "a PointMaze policy for 10 to 20 minutes); tests/test_own_envs_benchmark.py checks the maze's route rule"
    ),
    "pytest -m slow tests/test_learning.py -k another_route": (
        "the slow learning test on the two-route grid (about 20 minutes on 2 cores); the marker is checked below"
    ),
    "python benchmarks/own_envs.py --task two-route-grid --methods rbf --seeds 0 1 2": (
        "trains 3 two-policy grid populations (about 5 minutes each on 2 cores); the slow learning test runs "
        "the same population on seed 0"
    ),
    (
        "python benchmarks/own_envs.py --task minigrid-distshift --methods ppo rbf --seeds 0 1 2 3 --policies 2 "
        "--steps 200000"
    ): "trains 8 populations (about 30 minutes on one core); the same code path as the minigrid-empty8 line",
    "rllib-sipo train file benchmarks/archives_navigation.yaml --storage-path /tmp/sipo-bench": (
        "trains 3 policies and collects 2000 archive episodes of each (the real archives of the accuracy "
        "table); tests/diversity/test_coreset.py checks the coreset against the exact kernel on trajectories"
    ),
    (
        "python benchmarks/intrinsic_reward.py --part accuracy "
        "--archives '/tmp/sipo-bench/archives-navigation/archives/*.parquet'"
    ): "reads the archives of the line above; tests/diversity/test_coreset.py covers the estimator's error",
    "OMP_NUM_THREADS=1 python benchmarks/throughput.py --part versus-authors --authors-repo /path/to/sipo": (
        "needs a checkout of the authors' repository (github.com/garrett4wade/sipo), which CI does not have; "
        "tests/test_authors_navigation.py checks how the benchmark reads their log"
    ),
    'pip install -e ".[docs]"': "installs the docs extra; the test extra (.ci/run) installs the same packages",
    "sphinx-build -E -W --keep-going -b html docs docs/_build/html": (
        "tests/test_docs_build.py runs this build with these options"
    ),
    "apt-get install -y chromium": "a system package (root, network); for the screenshots of docs/README.md",
    (
        "chromium --headless --no-sandbox --disable-gpu --hide-scrollbars --window-size=1280,1600 "
        "--screenshot=/tmp/index.png docs/_build/html/index.html"
    ): "a screenshot of the built manual, looked at by a person; needs Chromium, which CI does not install",
    "python benchmarks/chaos.py --trials 20 --seed 0 --markdown runs/chaos20.md --workdir runs/chaos_work": (
        "the provenance line of the chaos table the benchmark wrote (docs/results/_generated_chaos_table.md): the "
        "same benchmark as the documented chaos command, which the slow suite runs with a small budget"
    ),
    "rllib-sipo calibrate RUN_DIR": (
        "needs a trained population; tests/population/test_auto_calibration.py runs it on one and checks the "
        "matrix, self-spreads, suggestion and verdicts it prints"
    ),
}
"""Documented commands not run here, each with the reason."""


# --- finding the commands -----------------------------------------------------------------------------


def _normalized(command: str) -> str:
    """One command as its shell words joined back (quotes normalized, comments and spacing dropped)."""
    return shlex.join(shlex.split(command, comments=True))


def shell_commands(text: str) -> list[str]:
    """Every command of the ``bash`` blocks (continuation lines joined, ``&&`` chains split) and of the
    inline code spans that start with one of :data:`COMMAND_WORDS`, in document order."""
    found = []  # (offset, command)
    for block in re.finditer(r"```bash\n(.*?)```", text, re.S):
        for line in block.group(1).replace("\\\n", " ").splitlines():
            if shlex.split(line, comments=True):
                found += [(block.start(), part) for part in line.split(" && ")]
    prose = re.sub(r"```.*?```", lambda m: " " * len(m.group(0)), text, flags=re.S)
    for span in re.finditer(r"`([^`\n]+)`", prose):
        words = span.group(1).split()
        first = next((w for w in words if "=" not in w), "")  # skip VAR=value prefixes
        # A bare program name (`rllib-sipo`) or subcommand name (`rllib-sipo train`) is a name, not a command.
        if first in COMMAND_WORDS and len(words) > (2 if first == "rllib-sipo" else 1):
            found.append((span.start(), span.group(1)))
    return [_normalized(command) for _, command in sorted(found, key=lambda item: item[0])]


def documented_commands() -> list[str]:
    commands = []
    for path in DOCS:
        commands += [c for c in shell_commands(path.read_text()) if c not in commands]
    return commands


def test_finds_block_and_inline_commands():
    text = (
        "Run `python benchmarks/x.py --a 1` or `OMP_NUM_THREADS=1 rllib-sipo summary D`; not `rllib-sipo`, "
        "not `rllib-sipo train`.\n"
        "```bash\npip install -e . && rllib-sipo train file f.yaml \\\n    --stop '{\"k\": 1}'  # a comment\n```\n"
    )
    assert shell_commands(text) == [
        "python benchmarks/x.py --a 1",
        "OMP_NUM_THREADS=1 rllib-sipo summary D",
        "pip install -e .",
        "rllib-sipo train file f.yaml --stop '{\"k\": 1}'",
    ]


def recorded_table_commands() -> set[str]:
    """The commands in the provenance lines of the recorded results tables (benchmarks/results_record.py): the
    benchmark runs that wrote them; tests/test_results_record.py checks the tables, and the record path runs
    there and in tests/test_compare_benchmark.py."""
    from benchmarks import results_record

    names = [name for name in results_record.RENDERERS if results_record.data_path(name).exists()]
    return {_normalized(results_record.read_record(name)[1]["command"]) for name in names}


def test_every_documented_command_is_run_here_or_excused():
    documented = [c for c in documented_commands() if c not in recorded_table_commands()]
    run_here, excused = [_normalized(c) for c in RUN_HERE], {_normalized(c) for c in EXCUSED}
    unlisted = [c for c in documented if c not in run_here and c not in excused]
    assert not unlisted, "documented commands neither run by tests/test_readme.py nor excused:\n" + "\n".join(unlisted)
    stale = [c for c in [*run_here, *excused] if c not in documented]
    assert not stale, "listed in tests/test_readme.py but no longer in the docs:\n" + "\n".join(stale)
    assert run_here == [c for c in documented if c in run_here], "RUN_HERE must follow the docs' order"


def test_excused_commands_name_what_exists():
    """The excused install and test commands name extras, markers, files and CI lines that exist."""
    setup = configparser.ConfigParser()
    setup.read(REPO / "setup.cfg")
    extras = set(setup["options.extras_require"])
    assert {"test", "mujoco", "football"} <= extras, extras
    football = setup["options.extras_require"]["football"]
    for pin in ("gfootball==2.10.2", "gym==0.25.2", "six"):
        assert pin in football, (pin, football)
    assert "slow:" in setup["tool:pytest"]["markers"]
    ci = (REPO / ".ci" / "run").read_text().splitlines()
    assert 'pip install -e ".[test]" && pytest' in ci  # the README's test command, run by CI as written
    assert (REPO / "tests" / "envs" / "test_football.py").is_file()
    for command in EXCUSED:
        for word in shlex.split(command):
            if word.startswith("tuned_examples/"):
                assert (REPO / word).is_file(), word


NAMED_IN = [*DOCS, *sorted((REPO / "tuned_examples").glob("*.yaml")), *sorted((REPO / "notebooks").glob("*.ipynb"))]


def test_every_package_path_the_docs_name_exists():
    """``rllib_sipo/x/y.py`` files and ``rllib_sipo.x.y[.attr]`` names in the docs, tuned examples and
    notebooks exist (they went stale once when the package moved into one folder per layer)."""
    import importlib

    missing = []
    for path in NAMED_IN:
        text = path.read_text()
        for file in sorted(set(re.findall(r"rllib_sipo/[\w/]+\.py", text))):
            if not (REPO / file).is_file():
                missing.append(f"{path.name}: {file}")
        for dotted in sorted(set(re.findall(r"\brllib_sipo(?:\.\w+)+", text))):
            parts = dotted.split(".")
            for split in range(len(parts), 0, -1):  # the longest importable prefix, then attributes
                try:
                    found = importlib.import_module(".".join(parts[:split]))
                    break
                except ImportError:
                    continue
            for attribute in parts[split:]:
                found = getattr(found, attribute, None)
            if found is None:
                missing.append(f"{path.name}: {dotted}")
    assert not missing, "the docs name what does not exist:\n" + "\n".join(missing)


# --- running them -------------------------------------------------------------------------------------


def smoke_version(command: str) -> list[str]:
    """The shell words to run for a documented command (see the module docstring)."""
    words = shlex.split(SYNOPSIS.get(command, command))
    if words[:2] == ["rllib-sipo", "train"]:
        words = _replace_option(words, "--stop", json.dumps(SMOKE_STOP_FOR.get(command, SMOKE_STOP)))
        if not _trains_jointly(words):
            words = _replace_option(words, "--num-policies", SMOKE_POLICIES)
        config = json.loads(_option(words, "--config") or "{}")
        words = _replace_option(words, "--config", json.dumps({**config, **TINY_TRAINING}))
    elif words[:2] == ["rllib-sipo", "evaluate"]:
        words = _replace_option(words, "--episodes", SMOKE_EPISODES)
    script = next((w for w in words if w.startswith("benchmarks/")), None)
    part = f"{script} --part {_option(words, '--part')}"
    if part in BENCHMARK_SMOKE_ARGS or script in BENCHMARK_SMOKE_ARGS:
        words = [*words, *BENCHMARK_SMOKE_ARGS.get(part, BENCHMARK_SMOKE_ARGS.get(script))]
    return words


def _trains_jointly(words: list[str]) -> bool:
    """Whether ``rllib-sipo train file PATH ...`` names a joint experiment (``pbt_members`` or SMERL's
    ``smerl_latents`` in its config: its policies train in one trial and must number its members)."""
    from rllib_sipo.population.experiment import load_experiment_file

    if words[2] != "file":
        return False
    config = load_experiment_file(str(REPO / words[3])).config
    return bool(config.get("pbt_members") or config.get("smerl_latents"))


def _option(words: list[str], name: str):
    return words[words.index(name) + 1] if name in words else None


def _replace_option(words: list[str], name: str, value: str) -> list[str]:
    if name not in words:
        return [*words, name, value]
    at = words.index(name)
    return [*words[: at + 1], value, *words[at + 2 :]]


def to_argv(words: list[str], home: Path) -> tuple[dict, list[str]]:
    """Leading ``VAR=value`` words become the environment; ``python`` is this interpreter, ``rllib-sipo``
    the console script beside it (else ``python -m rllib_sipo``, the same entry point), ``~`` is ``home``."""
    env = {}
    while "=" in words[0] and not words[0].startswith("-"):
        key, value = words[0].split("=", 1)
        env[key] = value
        words = words[1:]
    words = [str(home) + w[1:] if w.startswith("~/") else w for w in words]
    if words[0] == "python":
        words = [sys.executable, *words[1:]]
    elif words[0] == "rllib-sipo":
        script = Path(sys.executable).parent / "rllib-sipo"
        words = [str(script), *words[1:]] if script.exists() else [sys.executable, "-m", "rllib_sipo", *words[1:]]
    return env, words


@pytest.fixture(scope="module")
def home(tmp_path_factory):
    """The scratch directory the commands run in: ``$HOME`` and the working directory."""
    directory = tmp_path_factory.mktemp("readme_home")
    for name in ("tuned_examples", "benchmarks"):
        (directory / name).symlink_to(REPO / name)
    (directory / "my_envs.py").write_text(own_env_module())  # the README's own-env module, as a user saves it
    return directory


def run_documented(command: str, home: Path) -> subprocess.CompletedProcess:
    extra_env, argv = to_argv(smoke_version(command), home)
    env = {
        **os.environ,
        "HOME": str(home),
        "OMP_NUM_THREADS": "1",
        "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")])),
        **extra_env,
    }
    return subprocess.run(argv, cwd=home, env=env, capture_output=True, text=True, timeout=TIMEOUT_S)


#: What each run must print (beyond exiting 0), so a command that silently does nothing fails.
EXPECTED_OUTPUT = {
    "rllib-sipo train": "SIPO population:",
    "rllib-sipo summary": "SIPO population:",
    "rllib-sipo evaluate": "report.md",
    "python -m rllib_sipo": "usage:",
    "my_envs:MyCartPole-v0": "calibrated",  # delta: auto chose its values after policy 1
    "benchmarks/gridworld_measures.py": "state-based measures rate pi_3 farther from pi_1 than pi_2 is: True",
    "benchmarks/landmarks.py": "distinct",
    "benchmarks/overhead.py": "SIPO-RBF K=1",
    "benchmarks/throughput.py": "env_steps_per_s",
    "benchmarks/intrinsic_reward.py --quick": "states/s",
    "benchmarks/intrinsic_reward.py --part scaling": "archive states M",
    "benchmarks/landmark_probe.py": "episodes ending on landmark",
    "benchmarks/chaos.py": "trials recovered completely",
    "benchmarks/scaling.py": "max_concurrent",
    "benchmarks/state_emd.py": "POT network simplex",
    "benchmarks/compare.py": "distinct strategies",
}


#: Commands of the guide pages (not the README or Getting started) whose smoke run trains a population, 35-40 s
#: each: they run with ``pytest -m slow``, so that the default suite stays under 20 minutes on 2 cores.
SLOW_GUIDE_COMMANDS = (
    "rllib-sipo train file tuned_examples/navigation_4_ce.yaml",
    "rllib-sipo train file tuned_examples/navigation_4_rspo.yaml",
    "rllib-sipo train file tuned_examples/navigation_4_pbt.yaml",
)


def _marked(command: str):
    """Benchmark smoke runs take a minute or more each on 2 cores, and the guide's baseline populations
    about 40 s: they run with ``pytest -m slow``."""
    script = next((w for w in shlex.split(command) if w.startswith("benchmarks/")), None)
    slow = script in BENCHMARK_SMOKE_ARGS or command in SLOW_GUIDE_COMMANDS
    marks = [pytest.mark.slow] if slow else []
    return pytest.param(command, marks=marks, id=command[:60])


@pytest.mark.parametrize("command", [_marked(c) for c in RUN_HERE])
def test_documented_command_runs(command, home):
    result = run_documented(command, home)
    output = result.stdout + result.stderr
    assert result.returncode == 0, f"{command!r} exited {result.returncode}:\n{output[-4000:]}"
    expected = [text for key, text in EXPECTED_OUTPUT.items() if key in command]
    assert expected, f"add what {command!r} prints to EXPECTED_OUTPUT"
    for text in expected:
        assert text in output, f"{command!r} did not print {text!r}:\n{output[-4000:]}"


def test_the_old_no_file_command_without_a_stop_is_refused(home):
    """What the README showed before: without a file or --stop the CLI names the missing budget."""
    env, argv = to_argv(["rllib-sipo", "train", "--env", "Navigation2D", "--num-policies", "2"], home)
    result = subprocess.run(argv, cwd=home, env={**os.environ, **env}, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "stop" in result.stderr.lower(), result.stderr[-2000:]


# --- the Python example -------------------------------------------------------------------------------


def _python_usage_block() -> str:
    text = README.read_text()
    section = text.split("## Python usage", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_readme_python_example_uses_the_public_top_level_names():
    imports = [line for line in _python_usage_block().splitlines() if line.startswith(("import ", "from "))]
    assert imports == [line for line in imports if line.startswith("from rllib_sipo import ")], imports


def test_readme_python_example_runs(ray_session, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    exec(compile(_python_usage_block(), str(README), "exec"), {"__name__": "__readme__"})
    out = capsys.readouterr().out
    assert "lambda_1" in out and "D_1" in out  # policy 2 was constrained by archive 1
    assert (tmp_path / "archive_1.parquet").exists() and (tmp_path / "archive_2.parquet").exists()


# --- every Python block of the README and the Getting-started page --------------------------------------


def python_blocks(path: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(), re.S)


def own_env_module() -> str:
    """The README's ``my_envs.py`` block (the env module of its own-environment command); the own-env
    guide shows the same file."""
    blocks = [b for b in python_blocks(README) if b.startswith("# my_envs.py")]
    assert len(blocks) == 1, "the README shows one my_envs.py block"
    guide = [b for b in python_blocks(REPO / "docs" / "guide" / "own-env.md") if b.startswith("# my_envs.py")]
    assert guide == blocks, "docs/guide/own-env.md shows the README's my_envs.py as it is"
    return blocks[0]


def test_the_own_env_command_names_the_module_of_the_block():
    words = shlex.split(OWN_ENV_COMMAND)
    module, env_id = words[words.index("--env") + 1].split(":")
    assert module == "my_envs" and f'gym.register("{env_id}"' in own_env_module()
    assert json.loads(_option(words, "--config"))["delta"] == "auto"


def test_every_python_block_of_the_readme_and_getting_started_is_run_here():
    """The README's Python usage block runs in :func:`test_readme_python_example_runs`; every other block
    of the README and of docs/getting-started.md runs in :func:`test_python_block_runs`."""
    blocks = [*python_blocks(README), *python_blocks(GETTING_STARTED)]
    assert _python_usage_block() in blocks and len(blocks) == 1 + len(OTHER_PYTHON_BLOCKS)


OTHER_PYTHON_BLOCKS = [
    pytest.param(path, index, id=f"{path.name}-{index}")
    for path in (README, GETTING_STARTED)
    for index, block in enumerate(python_blocks(path))
    if block != _python_usage_block()
]


@pytest.mark.parametrize("path, index", OTHER_PYTHON_BLOCKS)
def test_python_block_runs(path, index, ray_session, tmp_path, monkeypatch, capsys):
    """Each block as a user pastes it, in a fresh directory (its ``runs/`` lands there)."""
    monkeypatch.chdir(tmp_path)
    block = python_blocks(path)[index]
    namespace = {"__name__": f"__{path.stem}__"}
    exec(compile(block, f"{path.name} (python block {index})", "exec"), namespace)
    if "train_population(" in block:  # the Getting-started population: two policies, the second constrained
        result = namespace["result"]
        assert [r["status"] for r in result.policies] == ["finished", "finished"]
        assert "lambda_j" in capsys.readouterr().out


# --- the README's results summary against the results files -----------------------------------------

#: A number of the results summary: a decimal (``3.83``, ``1.12``) or a count (``20 of 20``).
RESULT_NUMBER = re.compile(r"(?<![\w.])(\d+\.\d+|\d+ of \d+)(?![\d])")


def results_summary(text: str) -> list[tuple[str, str, list[str]]]:
    """``(bullet, linked file, numbers)`` of every bullet of the README's Results section."""
    section = text.split("\n## Results\n", 1)[1].split("\n## ", 1)[0]
    bullets = []
    for bullet in re.findall(r"^- (.*?)(?=^- |^\S|\Z)", section, re.S | re.M):
        link = re.search(r"\]\((docs/results/[^)]+\.md)\)", bullet)
        assert link, f"a results summary line links to its results page: {bullet!r}"
        bullets.append((bullet, link.group(1), RESULT_NUMBER.findall(bullet)))
    return bullets


def page_with_includes(path: Path) -> str:
    """A results page's text with the files it ``{include}``\\ s (the generated tables) appended."""
    text = path.read_text()
    included = re.findall(r"^```\{include\} (\S+)$", text, re.M)
    return "\n".join([text, *((path.parent / name).read_text() for name in included)])


def numbers_missing(numbers: list[str], source: str) -> list[str]:
    return [n for n in numbers if not re.search(rf"(?<![\w.]){re.escape(n)}(?![\d])", source)]


def test_every_readme_result_number_is_in_the_results_file_it_links():
    summary = results_summary(README.read_text())
    assert len(summary) >= 5 and sum(len(numbers) for _, _, numbers in summary) >= 15, summary
    wrong = []
    for bullet, file, numbers in summary:
        missing = numbers_missing(numbers, page_with_includes(REPO / file))
        if missing:
            wrong.append(f"{file}: {missing} (README: {bullet.strip()[:120]}...)")
    assert not wrong, "README results summary numbers not in the results file they link:\n" + "\n".join(wrong)


def test_the_results_check_fails_on_a_changed_number():
    """The check above fails when a summary number is changed by one digit, or a count altered."""
    text = README.read_text()
    bullet, file, numbers = results_summary(text)[0]
    source = page_with_includes(REPO / file)
    assert not numbers_missing(numbers, source)
    changed = numbers[0][:-1] + str((int(numbers[0][-1]) + 1) % 10)
    assert numbers_missing([changed], source) == [changed] or changed in numbers
    assert numbers_missing(["19 of 20"], "20 of 20 trials") == ["19 of 20"]
    assert numbers_missing(["3.5"], "3.50 (0.50)") == ["3.5"]  # a rounded number is not the same number
