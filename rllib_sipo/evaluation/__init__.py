"""Evaluating what a population produced.

- :mod:`~rllib_sipo.evaluation.metrics`: the paper's measures (state L2, state EMD, det(K), ...),
  pure numpy/scipy.
- :mod:`~rllib_sipo.evaluation.rollouts`: rolling out every finished policy of a run directory.
- :mod:`~rllib_sipo.evaluation.report`: report.md / report.json.
- :mod:`~rllib_sipo.evaluation.plots`: trajectories, heatmaps, diversity matrix, learning curves.
"""
