"""Archives: the visited states of finished policies, as files (paper Alg. 1 line 30-31).

The second layer (``diversity <- archives <- algorithm <- ...``), below both the archive's writer
(:func:`rllib_sipo.algorithm.collect.collect_archive`) and its readers (the learner, the driver,
evaluation):

- :mod:`~rllib_sipo.archives.format`: the Parquet archive format, its metadata and checksum.
- :mod:`~rllib_sipo.archives.storage`: file operations on local paths and pyarrow URIs (atomic
  writes with fsync), and the JSON-safe rendering every JSON file of a run directory goes through.
- :mod:`~rllib_sipo.archives.lock`: the lock that keeps one driver per run directory.

No Ray imports.
"""
