"""The ``rllib-sipo`` console script and ``python -m rllib_sipo``: the hash seed first, then the CLI.

:func:`rllib_sipo.population.hash_seed.restart_with_fixed_hash_seed` replaces the process when the shell set
no ``PYTHONHASHSEED``; doing it here, before :mod:`rllib_sipo.cli` imports RLlib and pandas (about 3 s),
keeps that restart from doubling every command's start-up.
"""

from rllib_sipo.population.hash_seed import restart_with_fixed_hash_seed


def main() -> int:
    """Runs the command line of this process (see :func:`rllib_sipo.cli.main`); returns its exit code."""
    restart_with_fixed_hash_seed()  # archives are collected in this process: the same agent order every run
    from rllib_sipo.cli import main as cli_main

    return cli_main()
