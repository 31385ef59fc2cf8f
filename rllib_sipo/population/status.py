"""``rllib-sipo summary``: the table of a population or sweep directory, from its manifests (no training)."""

from __future__ import annotations

from rllib_sipo.archives import storage
from rllib_sipo.population import manifest as M
from rllib_sipo.population import progress
from rllib_sipo.population.experiment import ExperimentSpecError
from rllib_sipo.population.sweep import SAMPLE_DIR, SAMPLES, SWEEP_MANIFEST_FILE, SWEEP_TABLE_MD, read_sweep_manifest


def population_status(run_dir: str) -> str:
    """The summary of a population or sweep directory, from its manifests (no training)."""
    run_dir = storage.normalize(run_dir)
    manifest = M.Manifest.load(run_dir)
    if manifest is not None:
        return progress.population_table(manifest.data)
    sweep_path = storage.join(run_dir, SWEEP_MANIFEST_FILE)
    if storage.exists(sweep_path):
        table = storage.join(run_dir, SWEEP_TABLE_MD)
        recorded = read_sweep_manifest(run_dir)
        parts = [f"SIPO sweep: {run_dir} ({len(recorded[SAMPLES])} samples)"]
        for sample in recorded[SAMPLES]:
            sample_dir = storage.inside(run_dir, sample[SAMPLE_DIR], what=f"{SWEEP_MANIFEST_FILE}'s {SAMPLE_DIR}")
            sample_manifest = M.Manifest.load(sample_dir)
            parts.append(
                progress.population_table(sample_manifest.data)
                if sample_manifest
                else f"{sample[SAMPLE_DIR]}: not started"
            )
        if storage.exists(table):
            parts.append(storage.read_text(table))
        return "\n\n".join(parts)
    raise ExperimentSpecError(
        f"{run_dir} holds neither {M.MANIFEST_FILE} nor {SWEEP_MANIFEST_FILE}. Fix: pass the run directory printed by "
        "`rllib-sipo train` (<storage_path>/<experiment name>)."
    )
