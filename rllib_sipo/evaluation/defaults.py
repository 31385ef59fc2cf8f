"""The defaults of ``rllib-sipo evaluate`` (:mod:`rllib_sipo.evaluation.rollouts`), in a module of their own:
the CLI shows them in its help without importing Ray, RLlib or torch."""

DEFAULT_EPISODES = 10
DEFAULT_MAX_STATES = 2000
"""Visited states per policy kept (uniform subsample) for the all-states EMD. Every reached state of the
default 10 evaluation episodes of the navigation and multi-agent envs (up to 200 steps each) fits under it;
an exact transport between two 2000-state sets takes about a second with POT's network simplex (issue 14,
``benchmarks/state_emd.py``). ``None`` keeps every state (the transport's cost grows ~quadratically)."""
DEFAULT_SIGMA_HAT = 0.4
"""``sigma_hat`` of Eq. 9. The paper uses 1 (SMAC, Table 3), 0.4 (GRF, Table 6) and 0.15 (GRF 3v1 with
M = 10, Table 7). 0.4 is the GRF value, whose pitch coordinates live in ``[-1, 1]`` like the
navigation arena: two policies 0.4 apart at a timestep score ``exp(-1/2) = 0.61``, two that end at
different landmarks (>= 0.6 apart) score < 0.33 there."""
DEFAULT_SEED = 0
