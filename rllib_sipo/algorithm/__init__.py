"""One SIPO training run (paper Alg. 1, lines 8-28): what RLlib builds from a ``SIPOConfig``.

- :mod:`~rllib_sipo.algorithm.settings`: SIPO's hyperparameters, declared once (no Ray).
- :mod:`~rllib_sipo.algorithm.sipo`: ``SIPOConfig`` (PPO's config plus the settings) and ``SIPO``
  (PPO's training step plus the dual step).
- :mod:`~rllib_sipo.algorithm.learner`, :mod:`~rllib_sipo.algorithm.rl_module`,
  :mod:`~rllib_sipo.algorithm.connectors`: the learner, the multi-head RLModule and the learner
  connector pieces that compute intrinsic rewards and per-head advantages.
- :mod:`~rllib_sipo.algorithm.archive_states`: ``ArchiveStates``, the archives one learner scores
  against (normalized per module), shared by the reward connector and the WD critic loss.
- :mod:`~rllib_sipo.algorithm.collect`: rolling out a trained algorithm into an archive.
- :mod:`~rllib_sipo.algorithm.constants`: batch columns, metric and module keys.
"""
