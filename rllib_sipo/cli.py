"""The ``rllib-sipo`` command (also ``python -m rllib_sipo``).

Ray 2.61 ships no ``rllib`` command; ``rllib-sipo train file X.yaml`` takes the same classic
``rllib train file`` YAML (``run``, ``env``, ``stop``, ``config``) plus a ``sipo:`` block (see
:mod:`rllib_sipo.population.experiment`). Subcommands:

* ``rllib-sipo train file FILE.yaml [options]``: train (or resume) the population of the file;
* ``rllib-sipo train --env NAME --num-policies M [options]``: the same without a file;
* ``rllib-sipo summary RUN_DIR``: print the summary table of a population or sweep directory;
* ``rllib-sipo evaluate RUN_DIR [--episodes N]``: roll out every policy, write ``RUN_DIR/report/``
  (see :mod:`rllib_sipo.evaluation.report`).

Exit codes: 0 done, 1 training failed (rerun resumes), 2 bad input (found before Ray starts; nothing
written) or a run directory no rerun can fix (a finished policy's archive missing or changed), 3 the run directory is in use by another driver (nothing changed), 130 stopped by SIGINT
(Ctrl-C) and 143 by SIGTERM, at any moment (rerun resumes).
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import sys
import warnings
from typing import List, Optional

from rllib_sipo.archives import storage
from rllib_sipo.evaluation import defaults as evaluation_defaults
from rllib_sipo.population.hash_seed import with_fixed_hash_seed
from rllib_sipo.population.signals import RESUME_HINT, DriverStopped, StopSignals, init_ray, shutdown_ray
from rllib_sipo.setting_names import DEPRECATION_NOTE

EXIT_OK = 0
EXIT_TRAINING_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_RUN_DIR_IN_USE = 3
EXIT_INTERRUPTED = 130  # = signals.EXIT_CODES[SIGINT]; SIGTERM gives 143
DEFAULT_STORAGE_PATH = "~/ray_results"

_TRAIN_EPILOG = """\
examples:
  rllib-sipo train file tuned_examples/navigation_quick.yaml
  rllib-sipo train file tuned_examples/navigation_quick.yaml --num-policies 5 --storage-path /tmp/sipo
  rllib-sipo train file tuned_examples/navigation_sweep.yaml        # grid_search in config: a sweep
  rllib-sipo train file tuned_examples/navigation_sweep.yaml --max-concurrent 4   # its 4 samples at once
  rllib-sipo train file tuned_examples/navigation_quick.yaml --ray-address 10.0.0.1:6379 --storage-path s3://b/runs
  rllib-sipo train --env Navigation2D --num-policies 2 \\
      --stop '{"num_env_steps_sampled_lifetime": 4000}' \\
      --config '{"num_env_runners": 0, "env_config": {"num_landmarks": 3}, "diversity_features": [0, 1], "delta": 1.0}'

num_env_runners 0 samples in the trainer process: PPO's default of 2 remote env runners needs 3 CPUs.
The run directory is <storage-path>/<experiment name>. Rerunning the same command on it resumes:
finished policies are skipped (never retrained or overwritten), an interrupted one continues
from its latest checkpoint. See <run dir>/population.json for what happened.

trust: a YAML file is code; trust it as you would a script. These fields import Python modules (so run
them) while the config is checked, before Ray starts: env in gymnasium's module syntax
('env: "my_pkg.envs:Maze-v0"' imports my_pkg.envs), config.callbacks / callbacks_class class paths
('callbacks: "my_pkg.cb.LogStates"' imports my_pkg.cb) and RLlib's other class paths (sample_collector,
exploration_config.type, replay_buffer_config.type, model.custom_model); modules are found on sys.path
(the current directory, PYTHONPATH). This command has no option of its own that imports a module.
Resuming a run directory loads its checkpoints, which are pickles (code) too: every path its manifest
names must lie inside it. See docs/reliability.md.

exit codes: 0 done; 1 training failed (rerun resumes) or the disk is full (free space, then rerun);
2 bad input (refused before Ray starts, nothing written) or a damaged run directory that no rerun can
fix (a finished policy's archive missing or changed); 3 the run directory is in use by another
driver; 130 / 143 stopped by SIGINT / SIGTERM (rerun resumes).
"""


def _add_train_options(parser: argparse.ArgumentParser) -> None:
    """Options shared by ``train`` and ``train file`` (defaults suppressed so neither clobbers the other)."""
    s = argparse.SUPPRESS
    parser.add_argument(
        "--env",
        default=s,
        metavar="NAME",
        help="RLlib env name (e.g. Navigation2D, GridWorld, CooperativeLandmarks) or gymnasium id; "
        "required without a file, overrides the file's env otherwise.",
    )
    parser.add_argument(
        "--num-policies",
        type=int,
        default=s,
        metavar="M",
        help="number of policies M trained one after another (overrides sipo.num_policies). "
        "Rerunning a finished population with a larger M extends it.",
    )
    parser.add_argument(
        "--storage-path",
        default=s,
        metavar="DIR",
        help=f"parent of the run directory (local path or pyarrow URI such as s3://bucket/dir); "
        f"the run directory is DIR/<experiment name>. Default: the file's storage_path, "
        f"else {DEFAULT_STORAGE_PATH}.",
    )
    parser.add_argument(
        "--name",
        default=s,
        metavar="NAME",
        help="experiment name (the run directory's name); default: the YAML's top-level name, "
        "or 'sipo-<env>' without a file.",
    )
    parser.add_argument(
        "--stop",
        default=s,
        metavar="JSON",
        help="stop criterion of each policy's training as a JSON object, replacing the file's stop, e.g. "
        "'{\"num_env_steps_sampled_lifetime\": 20000}' (stops when any key reaches its value). Each key must be "
        "one a training result reports (rllib_sipo.population.stops.KNOWN_STOP_KEYS) and each budget > 0.",
    )
    parser.add_argument(
        "--config",
        default=s,
        metavar="JSON",
        help="SIPOConfig settings as a JSON object, merged on top of the file's config (nested "
        'dicts such as env_config merge key by key), e.g. \'{"delta": 1.0, "alpha": 0.5}\'. '
        'Values may be Tune search spaces ({"grid_search": [...]}), which makes a sweep.',
    )
    parser.add_argument(
        "--num-samples",
        type=int,
        default=s,
        metavar="N",
        help="Tune's num_samples for sweeps: repeats of the search space (default: the file's, else 1).",
    )
    parser.add_argument(
        "--max-concurrent",
        type=int,
        default=s,
        metavar="K",
        help="sweeps: train up to K populations (samples) at once, each in its own Ray task; the cluster "
        "must hold K trials at once (checked before training). Default: sipo.max_concurrent, else 1.",
    )
    parser.add_argument(
        "--ray-address",
        default=s,
        metavar="ADDRESS",
        help="address of a running Ray cluster (as for ray.init); default: start a local Ray, "
        "or use RAY_ADDRESS if set.",
    )
    parser.add_argument(
        "--num-cpus",
        type=int,
        default=s,
        metavar="N",
        help="CPUs of the local Ray instance started without --ray-address (default: all).",
    )
    parser.add_argument(
        "--verbose",
        type=int,
        choices=(0, 1, 2),
        default=s,
        help="0: only the final table; 1 (default): a line per training result and the table; "
        "2: also Tune's own reporter and the workers' logs.",
    )


# --------------------------------------------------------------------------------------------------
# The `rllib-sipo evaluate` subcommand.
# --------------------------------------------------------------------------------------------------

EVALUATE_DESCRIPTION = (
    "Roll out every finished policy of a population run and write RUN_DIR/report/: report.md and report.json "
    "(per policy: return, success rate, episode length, landmarks reached; pairwise state EMD matrices; "
    "population diversity det(K), paper App. B.2) and PNG plots (trajectories over the arena, state-visitation "
    "heatmaps, the diversity matrix, learning curves of return, lambda_j and D_j against delta). Only the "
    "report's own files are replaced; checkpoints, archives and the manifest are only read.\n\n"
    "Trust: an RLlib checkpoint is a pickle, i.e. code, and loading one runs it with your rights. evaluate "
    "loads only checkpoints inside RUN_DIR (a manifest path that leads outside it, by '..', an absolute path or "
    "a symlink, is refused with exit 2) and warns when RUN_DIR's files belong to another user. Evaluate only run "
    "directories you trust as you would a script (see docs/reliability.md)."
)
EVALUATE_EPILOG = """\
examples:
  rllib-sipo evaluate ~/ray_results/navigation-quick
  rllib-sipo evaluate /tmp/sipo/navigation-quick --episodes 20 --explore --report-dir /tmp/sipo/report_explore
"""


def _policy_list(text: str) -> List[int]:
    try:
        values = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        values = []
    if not values or any(v < 1 for v in values):
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of policy indices >= 1 (e.g. 1,3)")
    return values


def add_evaluate_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``rllib-sipo evaluate`` ."""
    parser.add_argument(
        "run_dir",
        metavar="RUN_DIR",
        help="a population run directory (holds population.json), as printed by `rllib-sipo train`",
    )
    parser.add_argument(
        "--episodes",
        type=int,
        default=evaluation_defaults.DEFAULT_EPISODES,
        metavar="N",
        help=f"whole episodes rolled out per policy (default {evaluation_defaults.DEFAULT_EPISODES})",
    )
    parser.add_argument(
        "--explore",
        action="store_true",
        help="sample actions from the policies instead of taking the deterministic (greedy) action; "
        "shows the spread the archives hold",
    )
    parser.add_argument(
        "--policies",
        type=_policy_list,
        default=None,
        metavar="I,J,...",
        help="evaluate only these 1-based policy indices (default: every finished policy)",
    )
    parser.add_argument(
        "--sigma-hat",
        type=float,
        default=evaluation_defaults.DEFAULT_SIGMA_HAT,
        metavar="S",
        help=f"sigma_hat of the population diversity kernel, Eq. 9 (default {evaluation_defaults.DEFAULT_SIGMA_HAT}; the "
        "paper uses 1, 0.4, 0.15)",
    )
    parser.add_argument(
        "--max-states",
        type=int,
        default=evaluation_defaults.DEFAULT_MAX_STATES,
        metavar="N",
        help=f"reached states per policy kept (uniform subsample) for the exact state EMD "
        f"(default {evaluation_defaults.DEFAULT_MAX_STATES})",
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=evaluation_defaults.DEFAULT_SEED,
        metavar="N",
        help="evaluation seed (policy i uses seed + i - 1 for its env and action sampling); "
        f"default {evaluation_defaults.DEFAULT_SEED}",
    )
    parser.add_argument(
        "--bins",
        type=int,
        default=40,
        metavar="N",
        help="bins per axis of the visitation heatmaps of continuous arenas (default 40; grid worlds use their cells)",
    )
    parser.add_argument(
        "--report-dir",
        default=None,
        metavar="DIR",
        help="write the report here instead of RUN_DIR/report (e.g. to keep a greedy and an "
        "--explore report side by side)",
    )
    parser.add_argument(
        "--no-plots",
        action="store_true",
        help="write only report.md and report.json, no PNG files (faster, no matplotlib)",
    )
    parser.add_argument("--quiet", action="store_true", help="print only the report's paths, not the per-policy table")


def evaluate_command(args) -> int:
    """Runs ``rllib-sipo evaluate`` for parsed ``args``; returns the exit code (2 on bad input).

    An RLlib checkpoint is a pickle, i.e. code: evaluating loads every finished policy's checkpoint and so
    runs what it holds. Only checkpoints inside the run directory are loaded (a manifest path leading
    outside it is refused, exit 2), and a run directory whose files belong to another user gets one
    warning first (:func:`rllib_sipo.evaluation.rollouts.files_of_other_users`).
    """
    from rllib_sipo.evaluation import report, rollouts  # Ray, RLlib and torch: only for this command

    _warn_if_written_by_another_user(args.run_dir, args.policies)
    try:
        result = report.write_report(
            args.run_dir,
            episodes=args.episodes,
            explore=args.explore,
            policies=args.policies,
            sigma_hat=args.sigma_hat,
            max_states=args.max_states,
            seed=args.seed,
            report_dir=args.report_dir,
            plots=not args.no_plots,
            bins=args.bins,
        )
    except (rollouts.EvaluationError, storage.OutsideRunDirectory) as error:
        print(f"rllib-sipo: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if not args.quiet:
        print(report.summary_text(result.report))
    print(
        f"rllib-sipo: report written to {result.report_dir}: "
        + ", ".join(sorted(os.path.basename(p) for p in result.files.values()))
    )
    return EXIT_OK


def _warn_if_written_by_another_user(run_dir: str, policies) -> None:
    """One warning (stderr) when what ``evaluate`` would load from ``run_dir`` belongs to another user."""
    from rllib_sipo.evaluation import rollouts

    owners = rollouts.files_of_other_users(run_dir, policies)
    if not owners:
        return
    described = "; ".join(
        f"uid {uid}: {', '.join(paths[:3])}{f' and {len(paths) - 3} more' if len(paths) > 3 else ''}"
        for uid, paths in sorted(owners.items())
    )
    print(
        f"rllib-sipo: warning: {run_dir} was written by another user ({described}; you are uid {os.getuid()}). "
        "Its checkpoints are pickles, i.e. code: evaluating loads them and runs that code with your rights. "
        "Go on only if you trust whoever wrote it as you would a script; otherwise stop now (Ctrl-C).",
        file=sys.stderr,
        flush=True,
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rllib-sipo",
        description="Train populations of diverse policies with SIPO on Ray RLlib. The classic `rllib train "
        "file` YAML format (removed from Ray 2.61) plus a `sipo:` block.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")
    commands.required = True

    train = commands.add_parser(
        "train",
        help="train (or resume) a population: `train file X.yaml` or `train --env NAME ...`",
        description="Train (or resume) a SIPO population: `rllib-sipo train file FILE.yaml [options]` reads a "
        "classic rllib YAML; `rllib-sipo train --env NAME --num-policies M [options]` needs no file.",
        epilog=_TRAIN_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _add_train_options(train)
    modes = train.add_subparsers(dest="train_mode", metavar="file FILE.yaml", title="train from a file (optional)")
    train_file = modes.add_parser(
        "file",
        help="train from a classic `rllib train file` YAML with a sipo: block",
        description="Train the experiment of a YAML file: a top-level experiment name with run: SIPO, env, stop, "
        "config (any SIPOConfig key; grid_search values make a sweep, one population per sample), "
        "optional num_samples and checkpoint_config, and a sipo: block (num_policies, archive_episodes, "
        "archive_explore, archive_keep_observations, max_concurrent, restart_infeasible, restart_patience). "
        "Options override the file.",
        epilog=_TRAIN_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    train_file.add_argument(
        "file", metavar="FILE.yaml", help="the experiment file, e.g. tuned_examples/navigation_quick.yaml"
    )
    _add_train_options(train_file)

    summary = commands.add_parser(
        "summary",
        help="print the summary table of a population or sweep run directory",
        description="Print the summary table of a run directory from its manifest (population.json or sweep.json); "
        "trains nothing.",
    )
    summary.add_argument("run_dir", metavar="RUN_DIR", help="a run directory printed by `rllib-sipo train`")

    calibrate = commands.add_parser(
        "calibrate",
        help="the diversity D between all archives of a run directory, each archive's self-spread, suggested "
        "delta/alpha and a verdict per pair",
        description="Measure, with the population's own measure, reward form, features and normalization, the D of "
        "every archive's episodes against every other archive, each archive's self-spread (its episodes against "
        "the rest of it: 'the same strategy again'), the delta and alpha that delta: auto / alpha: auto would choose "
        "(paper App. B.6), and a plain-language verdict per pair. Works on finished and partial populations; "
        "trains nothing. Trust: calibrate reads the archives (checksummed parquet) and unpickles no checkpoint, but "
        "an RLlib checkpoint is a pickle, i.e. code, and loading one runs it, so every path the manifest names must "
        "lie inside RUN_DIR (else exit 2); it also builds the population's recorded config, whose env module "
        "syntax and callbacks class paths import code: use it on run directories you trust as you would a script "
        "(see docs/reliability.md).",
    )
    calibrate.add_argument("run_dir", metavar="RUN_DIR", help="a population run directory")
    calibrate.add_argument("--c1", type=float, default=None, help="threshold margin over the self-spread (default 1.3)")

    evaluate = commands.add_parser(
        "evaluate",
        help="roll out every policy of a population run and write RUN_DIR/report/ (markdown, JSON, plots)",
        description=EVALUATE_DESCRIPTION,
        epilog=EVALUATE_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_evaluate_arguments(evaluate)
    return parser


def _option(args, name, default=None):
    return getattr(args, name, default)


def _read_spec(args):
    """The experiment file and options as a spec, not yet checked against RLlib: this much needs no Ray,
    RLlib or torch, and names the run directory."""
    from rllib_sipo.population import experiment as X

    if args.train_mode == "file":
        spec = X.load_experiment_file(args.file)
    else:
        if _option(args, "env") is None:
            raise X.ExperimentSpecError(
                "rllib-sipo train: no experiment file and no --env. Fix: `rllib-sipo train file X.yaml` or "
                "`rllib-sipo train --env Navigation2D --num-policies 2 --stop '{...}' --config '{...}'`."
            )
        spec = X.ExperimentSpec(name=f"sipo-{args.env}", config={}, stop=None)
    spec = X.apply_overrides(
        spec,
        env=_option(args, "env"),
        num_policies=_option(args, "num_policies"),
        stop=X.parse_json_option("--stop", _option(args, "stop")),
        config=X.parse_json_option("--config", _option(args, "config")),
        num_samples=_option(args, "num_samples"),
        storage_path=_option(args, "storage_path"),
        name=_option(args, "name"),
        max_concurrent=_option(args, "max_concurrent"),
    )
    return spec


def _check_spec(spec):
    """Everything about the spec that can be checked before Ray starts (imports RLlib for its config keys)."""
    from rllib_sipo.population import experiment as X

    if spec.stop is None:
        raise X.ExperimentSpecError(
            "No stop criterion: each policy's training needs one. Fix: set stop: in the file or pass "
            "--stop '{\"num_env_steps_sampled_lifetime\": 20000}'."
        )
    X.validate_spec(spec)
    return spec


def file_in_the_way(path: str) -> Optional[str]:
    """The file (not a directory) at ``path`` or at its nearest existing parent, or None: what keeps
    ``path`` from being a run directory. Remote stores have no parents to walk: ``path`` itself only."""
    if storage.is_uri(path):
        return path if storage.exists(path) and not storage.is_dir(path) else None
    current = os.path.abspath(os.path.expanduser(path))
    while not os.path.lexists(current) and os.path.dirname(current) != current:
        current = os.path.dirname(current)
    return None if os.path.isdir(current) else current


def check_run_directory(run_dir: str, sample_names: Optional[List[str]] = None) -> None:
    """What ``train`` refuses about the run directory before Ray starts (exit 2): a manifest that is not
    valid or names a path outside the run directory (``ManifestError``, ``storage.OutsideRunDirectory``),
    of the population, or of a sweep (``sweep.json``) and of each of its samples (``sample_names``)."""
    from rllib_sipo.population import manifest as M
    from rllib_sipo.population.experiment import ExperimentSpecError

    blocking = file_in_the_way(run_dir)
    if blocking:
        raise ExperimentSpecError(
            f"The run directory {run_dir} cannot be made: {blocking} is a file, not a directory. A run directory "
            "is <storage-path>/<experiment name>, a directory that holds the population. Fix: pass another "
            "--storage-path or --name, or move that file away."
        )
    if sample_names is None:
        M.Manifest.load(run_dir)
        return
    from rllib_sipo.population import sweep as sweep_module

    sweep_module.recorded_sample_dirs(run_dir)
    for name in sample_names:
        M.Manifest.load(storage.inside(run_dir, name, what="sweep sample directory"))


def _init_ray(args) -> None:
    verbose = _option(args, "verbose", 1)
    kwargs = {"include_dashboard": False, "log_to_driver": verbose >= 2}
    address = _option(args, "ray_address") or os.environ.get("RAY_ADDRESS")
    if address:
        kwargs["address"] = address
    else:
        # A local Ray of our own, as --help says: without "local", ray.init() joins any cluster that
        # `ray start` left on this machine (and then refuses --num-cpus).
        kwargs["address"] = "local"
        if _option(args, "num_cpus") is not None:
            kwargs["num_cpus"] = args.num_cpus
    ours = signal.getsignal(signal.SIGTERM)
    try:
        init_ray(runtime_env=with_fixed_hash_seed(), **kwargs)  # a group SIGTERM stops the driver, not Ray's GCS
    finally:  # ray.init leaves its own SIGTERM handler (sys.exit(15)) behind: the driver's again
        signal.signal(signal.SIGTERM, ours)


def _run_dir_of(spec) -> str:
    """The run directory of an experiment spec: ``<storage-path>/<experiment name>``."""
    return storage.join(storage.normalize(spec.storage_path or DEFAULT_STORAGE_PATH), spec.name)


def _train(args, spec) -> int:
    from rllib_sipo.population import driver
    from rllib_sipo.population import sweep as sweep_module
    from rllib_sipo.population.experiment import has_search_space

    verbose = _option(args, "verbose", 1)
    run_dir = _run_dir_of(spec)
    settings = spec.settings
    kwargs = dict(settings=settings, progress_output=verbose >= 1, tune_verbose=1 if verbose >= 2 else 0)
    sweep = has_search_space(spec.config) or spec.num_samples > 1
    print(
        f"rllib-sipo: {'sweep' if sweep else 'population'} {spec.name!r} from {spec.source}: "
        f"{settings.num_policies} polic{'y' if settings.num_policies == 1 else 'ies'}, stop {spec.stop}, run dir {run_dir}",
        flush=True,
    )
    # Everything that can be refused is refused before Ray starts (exit 2), and a second driver on the
    # same directory at once (exit 3); the driver takes the same lock again (it is reentrant).
    if sweep:
        samples = sweep_module.check_sweep(spec.config, settings.num_policies, spec.stop, spec.num_samples, **kwargs)
        check_run_directory(run_dir, [sample.name for sample in samples])
    else:
        driver.check_population(spec.config, settings.num_policies, spec.stop, **kwargs)
        check_run_directory(run_dir)
    lock = driver.hold_run_directory(run_dir, f"`rllib-sipo train` ({'sweep' if sweep else 'population'})")
    try:
        _init_ray(args)
        with StopSignals():  # the driver's handlers for the run (also if a callback replaced them)
            try:
                return _train_in(run_dir, spec, sweep, verbose, kwargs, sweep_module, driver)
            finally:
                shutdown_ray()  # here, where a signal is still reported as one, not at interpreter exit
    finally:
        lock.release()


def _train_in(run_dir, spec, sweep, verbose, kwargs, sweep_module, driver) -> int:
    settings = spec.settings
    if sweep:
        result = sweep_module.train_sweep(
            spec.config,
            settings.num_policies,
            run_dir,
            spec.stop,
            num_samples=spec.num_samples,
            max_concurrent=settings.max_concurrent,
            **kwargs,
        )
        if verbose < 1:
            print(result.table())
        print(_tensorboard_hint(run_dir), flush=True)
        failed = [e for e in result.errors if e]
        if failed:
            print(
                f"rllib-sipo: {len(failed)} sample(s) failed; rerun the same command to resume them.", file=sys.stderr
            )
            return EXIT_TRAINING_FAILED
        return EXIT_OK
    result = driver.train_population(spec.config, settings.num_policies, run_dir, spec.stop, **kwargs)
    if verbose < 1:
        print(result.summary())
    print(_tensorboard_hint(run_dir), flush=True)
    return EXIT_OK


def _tensorboard_hint(run_dir: str) -> str:
    """Where the population's TensorBoard view is (Tune's own hint names its driver artifacts instead)."""
    return f"rllib-sipo: TensorBoard of the whole population, one run per policy: tensorboard --logdir {run_dir}"


def main(argv: Optional[List[str]] = None) -> int:
    """Entry point of the ``rllib-sipo`` console script; returns the exit code.

    SIGINT and SIGTERM are the driver's from the first line on (:mod:`rllib_sipo.population.signals`):
    whenever one comes, even while modules load or Ray starts or stops, the command prints the same
    "rerun to resume" line and returns 130 / 143.
    """
    _working_directory_on_path()
    _show_deprecations()
    with StopSignals():
        try:
            ray_was_up = _ray_is_up()
            code = _main(build_parser().parse_args(argv))
            if not ray_was_up and _ray_is_up():  # a Ray this command started (not one of its caller's)
                shutdown_ray()
            return code
        except DriverStopped as stop:
            print(f"rllib-sipo: interrupted: {stop.message}", file=sys.stderr)
            return stop.exit_code
        except KeyboardInterrupt:  # a Ctrl-C raised by other code than the driver's handlers
            print(f"rllib-sipo: interrupted: stopped by SIGINT. {RESUME_HINT}", file=sys.stderr)
            return EXIT_INTERRUPTED


def _show_deprecations() -> None:
    """Shows the warnings for an old setting name in the YAML file or ``--config``
    (:mod:`rllib_sipo.setting_names`) once each: Python hides DeprecationWarnings outside ``__main__``,
    and the person at the command line is the one who can rename. ``-W`` or ``PYTHONWARNINGS``, where
    given, decide instead."""
    if not sys.warnoptions:
        warnings.filterwarnings("default", f"(?s).*{re.escape(DEPRECATION_NOTE)}", DeprecationWarning)


def _ray_is_up() -> bool:
    """Whether this process holds a Ray (without importing Ray). A Ray the command started (``train``,
    ``evaluate``, ``calibrate``) is shut down before :func:`main` returns, where a signal is still the
    driver's stop, rather than in Ray's exit handler, where a SIGTERM killed the process silently."""
    ray = sys.modules.get("ray")
    return ray is not None and ray.is_initialized()


def _working_directory_on_path() -> None:
    """Puts the working directory first on ``sys.path`` and on ``PYTHONPATH``, as ``python -m rllib_sipo``
    has it: the user's modules (an env named ``my_module:MyEnv-v0``, a callbacks class path) are found in
    the directory the command runs in, by this process and by the Ray workers it starts. The console
    script's own ``sys.path`` starts at its ``bin`` folder instead."""
    cwd = os.getcwd()
    if cwd not in sys.path and "" not in sys.path:
        sys.path.insert(0, cwd)
    paths = [path for path in os.environ.get("PYTHONPATH", "").split(os.pathsep) if path]
    if cwd not in paths:
        os.environ["PYTHONPATH"] = os.pathsep.join([cwd, *paths])


def _main(args) -> int:
    """Runs a parsed command line. For ``train`` the experiment spec is read and the run directory's lock
    asked about first, before Ray, RLlib and torch are imported (seconds, more under load): a second
    driver on a run directory in use exits 3 at once (:func:`rllib_sipo.archives.lock.refuse_if_held`)."""
    from rllib_sipo.archives.lock import RunDirectoryLocked, refuse_if_held
    from rllib_sipo.population.experiment import ExperimentSpecError

    spec = None
    if args.command == "train":
        try:
            spec = _read_spec(args)
            refuse_if_held(_run_dir_of(spec))
            spec = _check_spec(spec)
        except ExperimentSpecError as error:
            print(f"rllib-sipo: error: {error}", file=sys.stderr)
            return EXIT_BAD_INPUT
        except RunDirectoryLocked as error:
            print(f"rllib-sipo: error: {error}", file=sys.stderr)
            return EXIT_RUN_DIR_IN_USE
    return _run_command(args, spec)


def _run_command(args, spec) -> int:
    from rllib_sipo.population.driver import (
        CalibrationFailed,
        DiskFull,
        PopulationError,
        PopulationInterrupted,
        RunDirectoryDamaged,
        RunDirectoryInUse,
    )
    from rllib_sipo.population.experiment import ExperimentSpecError
    from rllib_sipo.population.manifest import ManifestError

    try:
        if args.command in ("evaluate", "calibrate", "summary"):
            blocking = file_in_the_way(args.run_dir)
            if blocking:
                raise ExperimentSpecError(
                    f"RUN_DIR {args.run_dir} is not a run directory: {blocking} is a file. Fix: pass the run directory "
                    "printed by `rllib-sipo train` (<storage-path>/<experiment name>, the directory holding "
                    "population.json or sweep.json)."
                )
        if args.command == "evaluate":
            return evaluate_command(args)
        if args.command == "calibrate":
            from rllib_sipo.diversity.calibration import DEFAULT_C1
            from rllib_sipo.population.calibration_report import run_directory_report

            try:
                print(run_directory_report(args.run_dir, c1=DEFAULT_C1 if args.c1 is None else args.c1))
            except (FileNotFoundError, ValueError) as error:
                print(f"rllib-sipo: error: {error}", file=sys.stderr)
                return EXIT_BAD_INPUT
            return EXIT_OK
        if args.command == "summary":
            from rllib_sipo.population.status import population_status

            print(population_status(args.run_dir))
            return EXIT_OK
        return _train(args, spec)
    except (ExperimentSpecError, ManifestError, storage.OutsideRunDirectory) as error:
        print(f"rllib-sipo: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except RunDirectoryInUse as error:
        print(f"rllib-sipo: error: {error}", file=sys.stderr)
        return EXIT_RUN_DIR_IN_USE
    except (RunDirectoryDamaged, CalibrationFailed) as error:  # a rerun cannot fix it: not exit 1 ("rerun resumes")
        print(f"rllib-sipo: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except PopulationInterrupted as error:
        print(f"rllib-sipo: interrupted: {error}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except DiskFull as error:  # nothing is lost: with space freed, a rerun resumes (exit 1)
        print(f"rllib-sipo: disk full: {error}", file=sys.stderr)
        return EXIT_TRAINING_FAILED
    except PopulationError as error:
        print(f"rllib-sipo: training failed: {error}", file=sys.stderr)
        return EXIT_TRAINING_FAILED
    except OSError as error:  # a full disk outside one population's driver (a sweep's own tables and manifest)
        from rllib_sipo.population.disk_full import disk_full_cause, disk_full_message

        cause = disk_full_cause(error)
        if cause is None:
            raise
        run_dir = _run_dir_of(spec) if spec is not None else storage.normalize(getattr(args, "run_dir", "."))
        print(f"rllib-sipo: disk full: {disk_full_message(cause, run_dir)}", file=sys.stderr)
        return EXIT_TRAINING_FAILED


if __name__ == "__main__":
    sys.exit(main())
