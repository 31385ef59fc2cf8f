"""Where one navigation policy's episodes end, iteration by iteration, against a finished population's archives.

Retrains policy ``--policy`` of a landmark population (``benchmarks/landmarks.py`` output) from scratch
against the archives it was trained against, with the manifest's settings (``--set key=json`` replaces
any), and prints per training iteration how many completed episodes ended on each landmark (``-1``:
time limit), the policy entropy, and ``lambda_j`` / ``D_j`` per archive. It tells an exploration miss
(the missing landmark is never reached) from a reward miss (it is reached, and the policy still leaves
it). The population itself is not touched.

    OMP_NUM_THREADS=1 python benchmarks/landmark_probe.py runs/landmarks/nl4/wd/seed1 --policy 4
    OMP_NUM_THREADS=1 python benchmarks/landmark_probe.py RUN_DIR --policy 4 --set entropy_coeff=0.05
"""

from __future__ import annotations

import argparse
import json
import os

import numpy as np
from ray.rllib.callbacks.callbacks import RLlibCallback

import rllib_sipo  # noqa: F401
from rllib_sipo.algorithm import constants as C
from rllib_sipo.envs.navigation import INFO_LANDMARK, NO_LANDMARK
from rllib_sipo.population import manifest as M
from rllib_sipo.population.experiment import build_sipo_config

COUNT_PREFIX = "probe_landmark_"


class LandmarkCounts(RLlibCallback):
    """Counts completed episodes by the landmark they end on (``info["landmark"]``, ``-1``: truncated)."""

    def on_episode_end(self, *, episode, metrics_logger, **kwargs):
        landmark = episode.get_infos()[-1].get(INFO_LANDMARK, NO_LANDMARK) if episode.is_terminated else NO_LANDMARK
        metrics_logger.log_value(f"{COUNT_PREFIX}{landmark}", 1, reduce="sum", clear_on_reduce=True)


def probe_config(run_dir: str, policy: int, overrides: dict):
    """The policy's SIPOConfig from the manifest, its archives re-rooted at ``run_dir``, ``overrides`` applied."""
    with open(os.path.join(run_dir, M.MANIFEST_FILE)) as stream:
        manifest = M.with_current_setting_names(json.load(stream))
    record = manifest[M.POLICIES][policy - 1]
    settings = {**record["config"], **overrides}
    settings["archives"] = [os.path.join(run_dir, a) for a in record[M.ARCHIVES_USED]]
    return build_sipo_config(settings).callbacks(LandmarkCounts)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir")
    parser.add_argument("--policy", type=int, required=True, help="which policy to retrain (2..M)")
    parser.add_argument("--iterations", type=int, default=40)
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=JSON", help="settings to replace")
    args = parser.parse_args(argv)
    overrides = {k: json.loads(v) for k, v in (item.split("=", 1) for item in args.set)}
    config = probe_config(args.run_dir, args.policy, overrides)
    import ray

    ray.init(address="local", num_cpus=1, include_dashboard=False, log_to_driver=False, configure_logging=False)
    landmarks = config.env_config.get("num_landmarks", 4)
    algo = config.build_algo()
    try:
        print(f"iteration  episodes ending on landmark 0..{landmarks - 1}, time limit  entropy  lambda_j D_j")
        for iteration in range(1, args.iterations + 1):
            result = algo.train()
            runners, sipo = result["env_runners"], result["sipo"]
            counts = [int(np.nan_to_num(runners.get(f"{COUNT_PREFIX}{k}", 0))) for k in [*range(landmarks), -1]]
            archives = int(sipo["num_archives"])
            constraint = " ".join(
                f"l{j}={sipo[f'lambda_{j}']:.1f} D{j}={C.per_archive_value(sipo, C.DIVERSITY, j):.2f}"
                for j in range(1, archives + 1)
            )
            entropy = result["learners"]["default_policy"]["entropy"]
            print(f"{iteration:3d}  {counts}  {entropy:.2f}  {constraint}", flush=True)
    finally:
        algo.stop()


if __name__ == "__main__":
    main()
