"""M SIPO runs chained by archives (paper Alg. 1, "iterative learning"), resumable.

- :mod:`~rllib_sipo.population.driver`: ``train_population``, one Tune trial per policy.
  The concerns its loop hands off (docs/architecture.md): :mod:`~rllib_sipo.population.population_plan`
  (checks before Ray starts), :mod:`~rllib_sipo.population.training_strategy` and
  :mod:`~rllib_sipo.population.joint_training` (IL or PBT), :mod:`~rllib_sipo.population.run_layout`,
  :mod:`~rllib_sipo.population.resume`, :mod:`~rllib_sipo.population.tune_trial`,
  :mod:`~rllib_sipo.population.restart_attempts`, :mod:`~rllib_sipo.population.auto_calibration`,
  :mod:`~rllib_sipo.population.diagnosis`, :mod:`~rllib_sipo.population.archive_collection`,
  :mod:`~rllib_sipo.population.errors`.
- :mod:`~rllib_sipo.population.sweep`: ``train_sweep``, one population per search-space sample.
- :mod:`~rllib_sipo.population.parallel`: a sweep's populations at once, one Ray task each.
- :mod:`~rllib_sipo.population.resources`: can the cluster place a trial? Checked before any starts.
- :mod:`~rllib_sipo.population.experiment`: the YAML experiment spec (``rllib train file`` format).
- :mod:`~rllib_sipo.population.manifest`: the run directory's ``population.json``.
- :mod:`~rllib_sipo.population.progress`: progress lines and summary tables.
- :mod:`~rllib_sipo.population.status`: ``rllib-sipo summary``.
- :mod:`~rllib_sipo.population.calibration`: ``delta``/``alpha`` "auto" and the D matrix between archives;
  :mod:`~rllib_sipo.population.calibration_report`: ``rllib-sipo calibrate``.
- :mod:`~rllib_sipo.population.constraints`: active / vacuous / infeasible diagnostics from Tune results.
"""
