"""Can the Ray cluster place a SIPO trial? Checked before any Tune trial starts.

A Tune trial of the ``"SIPO"`` trainable asks for one placement group,
``SIPO.default_resource_request(config)``: a bundle for the trial's main process (the Algorithm
actor; it also holds the learner when ``num_learners=0``), one per env runner, one per evaluation
env runner and one per learner (with its GPU when ``num_gpus_per_learner > 0``). When the cluster
cannot hold that group, Tune does not fail: it waits, forever, with one warning a minute. On a
2-core machine, PPO's default ``num_env_runners=2`` needs 3 CPUs, so a plain ``rllib-sipo train
--env CartPole-v1 ...`` would hang there. :func:`check_placement` turns that into an immediate
:class:`InsufficientResources` error with the numbers and the fix.

The check fails only when the groups can never be placed on the cluster's nodes as they are (a
bundle larger than every node, or more of a resource than the whole cluster has), never because the
cluster is busy right now: Tune then waits for resources as usual. ``concurrent`` > 1 (a sweep's
``max_concurrent``) asks that many trials to fit at once, the largest ones. An autoscaling cluster
reports only the nodes it has; set ``RLLIB_SIPO_SKIP_RESOURCE_CHECK=1`` there to let Tune wait for
new nodes.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from typing import Any, Dict, List, Mapping, Sequence

from rllib_sipo.population.experiment import ExperimentSpecError, build_sipo_config

#: Set to 1 to skip the check (autoscaling clusters, whose nodes appear only when asked for).
SKIP_CHECK_ENV = "RLLIB_SIPO_SKIP_RESOURCE_CHECK"
CPU = "CPU"
GPU = "GPU"
# Ray's placement strategies (PlacementGroupFactory.strategy); PACK and SPREAD may split a group over nodes.
STRICT_PACK = "STRICT_PACK"
STRICT_SPREAD = "STRICT_SPREAD"
# Roles of a trial's bundles, in the order Algorithm.default_resource_request lists them.
ROLE_MAIN = "main process"
ROLE_ENV_RUNNER = "env runner"
ROLE_EVAL_RUNNER = "evaluation env runner"
ROLE_LEARNER = "learner"
# SIPOConfig keys the fixes name.
NUM_ENV_RUNNERS = "num_env_runners"
NUM_GPUS_PER_LEARNER = "num_gpus_per_learner"
_TOLERANCE = 1e-6  # Ray's resource amounts are fixed-point with 4 decimals


class InsufficientResources(ExperimentSpecError):
    """The cluster can never place the trial's placement group; the message names the numbers and the fix."""


@dataclass(frozen=True)
class Bundle:
    """One bundle of a trial's placement group: who it is for and what it reserves."""

    role: str
    resources: Dict[str, float]


@dataclass
class TrialDemand:
    """The placement group one SIPO trial asks for (``SIPO.default_resource_request``)."""

    bundles: List[Bundle]
    strategy: str
    num_env_runners: int

    def total(self) -> Dict[str, float]:
        out: Dict[str, float] = {}
        for bundle in self.bundles:
            for name, amount in bundle.resources.items():
                out[name] = out.get(name, 0.0) + amount
        return {name: amount for name, amount in out.items() if amount > 0}

    def describe(self) -> str:
        """E.g. ``3 CPU: main process {CPU: 1} + 2 env runners x {CPU: 1}``."""
        groups: List[List[Any]] = []  # [role, resources, count]
        for bundle in self.bundles:
            if groups and groups[-1][0] == bundle.role and groups[-1][1] == bundle.resources:
                groups[-1][2] += 1
            else:
                groups.append([bundle.role, bundle.resources, 1])
        parts = [
            f"{role} {_render(resources)}" if count == 1 else f"{count} {role}s x {_render(resources)}"
            for role, resources, count in groups
        ]
        return f"{_render(self.total(), braces=False)}: " + " + ".join(parts)


def _amount(value: float) -> str:
    return str(int(value)) if float(value).is_integer() else f"{value:g}"


def _render(resources: Mapping[str, float], braces: bool = True, names: Sequence[str] = ()) -> str:
    """``{CPU: 1, GPU: 1}`` (or ``1 CPU, 1 GPU``): the positive amounts, and ``names`` even when 0."""
    shown = {name: amount for name, amount in resources.items() if amount > 0 or name in names}
    shown.update({name: 0.0 for name in names if name not in shown})
    if not braces:
        return ", ".join(f"{_amount(a)} {n}" for n, a in shown.items()) or "nothing"
    return "{" + ", ".join(f"{n}: {_amount(a)}" for n, a in shown.items()) + "}"


def trial_demand(config: Mapping[str, Any]) -> TrialDemand:
    """What one trial of ``config`` (a SIPOConfig dict without search spaces) reserves."""
    from rllib_sipo.algorithm.sipo import SIPO

    built = build_sipo_config(config)
    factory = SIPO.default_resource_request(built.to_dict())
    raw = [dict(bundle) for bundle in factory.bundles]
    runners = int(built.num_env_runners)
    learners = int(built.num_learners)
    evaluation = max(len(raw) - 1 - runners - learners, 0)
    roles = [ROLE_MAIN] + [ROLE_ENV_RUNNER] * runners + [ROLE_EVAL_RUNNER] * evaluation + [ROLE_LEARNER] * learners
    bundles = [Bundle(role, {k: float(v) for k, v in b.items()}) for role, b in zip(roles, raw)]
    return TrialDemand(bundles=bundles, strategy=str(factory.strategy), num_env_runners=runners)


def cluster_nodes() -> List[Dict[str, float]]:
    """The total resources of each alive node of the connected Ray cluster."""
    import ray

    return [
        {name: float(amount) for name, amount in node["Resources"].items()} for node in ray.nodes() if node["Alive"]
    ]


def _largest_totals(demands: Sequence[TrialDemand], concurrent: int) -> Dict[str, float]:
    """Per resource, the sum of the ``concurrent`` largest trial demands (the worst case at once)."""
    names = {name for demand in demands for name in demand.total()}
    return {name: sum(sorted((d.total().get(name, 0.0) for d in demands), reverse=True)[:concurrent]) for name in names}


def _max_concurrent_that_fits(demands: Sequence[TrialDemand], cluster: Mapping[str, float]) -> int:
    fits = 0
    for k in range(1, len(demands) + 1):
        if all(need <= cluster.get(name, 0.0) + _TOLERANCE for name, need in _largest_totals(demands, k).items()):
            fits = k
    return fits


def placement_problems(
    demands: Sequence[TrialDemand], nodes: Sequence[Mapping[str, float]], concurrent: int = 1
) -> List[str]:
    """Why the trials can never be placed on ``nodes`` (total resources per node), ``concurrent`` at once.

    Empty when they can (as far as totals and single nodes tell: Ray places PACK and SPREAD groups
    across nodes). No Ray calls: ``nodes`` come from :func:`cluster_nodes` or a test.
    """
    problems: List[str] = []
    cluster: Dict[str, float] = {}
    for node in nodes:
        for name, amount in node.items():
            cluster[name] = cluster.get(name, 0.0) + amount
    seen = set()
    for demand in demands:
        for bundle in demand.bundles:
            key = (bundle.role, tuple(sorted(bundle.resources.items())))
            if key in seen:
                continue
            seen.add(key)
            needed = {n: a for n, a in bundle.resources.items() if a > 0}
            if not any(all(a <= node.get(n, 0.0) + _TOLERANCE for n, a in needed.items()) for node in nodes):
                largest = {n: max((node.get(n, 0.0) for node in nodes), default=0.0) for n in needed}
                problems.append(
                    f"one {bundle.role} asks for {_render(needed)}, but no node has that much "
                    f"(the most any node has: {_render(largest, braces=False, names=list(needed))})"
                )
        if demand.strategy == STRICT_PACK:
            total = demand.total()
            if not any(all(a <= node.get(n, 0.0) + _TOLERANCE for n, a in total.items()) for node in nodes):
                problems.append(
                    f"placement_strategy {STRICT_PACK} puts the whole trial ({_render(total, braces=False)}) on one "
                    "node, and no node has that much"
                )
        if demand.strategy == STRICT_SPREAD and len(demand.bundles) > len(nodes):
            problems.append(
                f"placement_strategy {STRICT_SPREAD} puts each of the trial's {len(demand.bundles)} bundles on its "
                f"own node, and the cluster has {len(nodes)} node(s)"
            )
    for name, need in sorted(_largest_totals(demands, concurrent).items()):
        have = cluster.get(name, 0.0)
        if need > have + _TOLERANCE:
            who = "one trial needs" if concurrent == 1 else f"{concurrent} trials at once (max_concurrent) need"
            problems.append(f"{who} {_amount(need)} {name}, the cluster has {_amount(have)}")
    return problems


def _fixes(demands: Sequence[TrialDemand], nodes, concurrent: int) -> List[str]:
    cluster: Dict[str, float] = {}
    for node in nodes:
        for name, amount in node.items():
            cluster[name] = cluster.get(name, 0.0) + amount
    single = _largest_totals(demands, 1)
    need = _largest_totals(demands, concurrent)
    fixes = []
    if concurrent > 1 and all(single[n] <= cluster.get(n, 0.0) + _TOLERANCE for n in single):
        fits = _max_concurrent_that_fits(demands, cluster)
        fixes.append(f"lower max_concurrent to {fits} (what this cluster holds at once)")
    if need.get(CPU, 0.0) > cluster.get(CPU, 0.0) + _TOLERANCE:
        largest = max(demands, key=lambda d: d.total().get(CPU, 0.0))
        per_runner = next((b.resources.get(CPU, 0.0) for b in largest.bundles if b.role == ROLE_ENV_RUNNER), 0.0)
        if per_runner > 0:
            fixed = largest.total().get(CPU, 0.0) - largest.num_env_runners * per_runner
            room = math.floor((cluster.get(CPU, 0.0) / concurrent - fixed) / per_runner + _TOLERANCE)
            if 0 <= room < largest.num_env_runners:
                fixes.append(
                    f"use fewer env runners: {NUM_ENV_RUNNERS}={room} fits (CLI: --config "
                    f"'{json.dumps({NUM_ENV_RUNNERS: room})}'; sampling then runs in the trial's main process "
                    f"when it is 0)"
                )
        fixes.append(
            f"give Ray more logical CPUs: {_amount(need[CPU])} (CLI: --num-cpus {math.ceil(need[CPU])}; Python: "
            f"ray.init(num_cpus={math.ceil(need[CPU])}); they may exceed the cores, then processes share them)"
        )
        fixes.append("connect to a larger cluster (CLI: --ray-address HOST:PORT; Python: ray.init(address=...))")
    if need.get(GPU, 0.0) > cluster.get(GPU, 0.0) + _TOLERANCE:
        fixes.append(
            f"train on CPUs ({NUM_GPUS_PER_LEARNER}=0) or run on a cluster with {_amount(need[GPU])} GPU(s) "
            "(ray start --num-gpus N on the GPU nodes)"
        )
    custom = sorted(n for n in need if n not in (CPU, GPU) and need[n] > cluster.get(n, 0.0) + _TOLERANCE)
    if custom:
        fixes.append(
            f"start nodes with {custom} (ray start --resources '{{\"{custom[0]}\": N}}') or remove them from the "
            "config's custom_resources_per_env_runner / custom_resources_per_learner / custom_resources_for_main_process"
        )
    fixes.append(f"if the cluster autoscales, set {SKIP_CHECK_ENV}=1 so Tune waits for new nodes")
    return fixes


def check_placement(
    configs: Sequence[Mapping[str, Any]], *, concurrent: int = 1, what: str = "a SIPO trial"
) -> List[TrialDemand]:
    """Raises :class:`InsufficientResources` when the connected cluster can never place ``concurrent``
    trials of ``configs`` (SIPOConfig dicts, one per population) at once. Returns the demands."""
    demands = [trial_demand(config) for config in configs]
    if os.environ.get(SKIP_CHECK_ENV) == "1" or not demands:
        return demands
    nodes = cluster_nodes()
    concurrent = max(1, min(concurrent, len(demands)))
    problems = placement_problems(demands, nodes, concurrent)
    if problems:
        largest = max(demands, key=lambda d: sum(d.total().values()))
        wanted = sorted({name for demand in demands for name in demand.total()})
        cluster = {name: sum(node.get(name, 0.0) for node in nodes) for name in wanted}
        raise InsufficientResources(
            f"The Ray cluster cannot place {what}; Tune would wait for it forever. Each trial reserves "
            f"{largest.describe()}. The cluster has {len(nodes)} node(s) with "
            f"{_render(cluster, braces=False, names=wanted)} "
            f"in all. Problems: {'; '.join(problems)}. Fix: " + "; or ".join(_fixes(demands, nodes, concurrent)) + "."
        )
    return demands
