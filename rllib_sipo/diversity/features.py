"""Diversity features: which part of a state the intrinsic reward compares (paper Sec. 5.2, App. F.1).

SIPO compares *states*, but rarely the raw observation: the paper uses the agents' positions in
navigation, the attackers and the ball in football (App. C.2), the first 45 dimensions in Humanoid,
and in multi-agent games the *global* state of all agents (Sec. 5.2 "Implementation").
A :class:`FeatureSpec` says where the features come from; it is plain data (a dict), so it can be
written into an archive's metadata and compared when the archive is read.

Accepted ``diversity_features`` values (``SIPOConfig.training(diversity_features=...)``):

* ``None`` or ``"observation"``: the whole (flattened) observation;
* a list of ints, e.g. ``[0, 1]``: those observation indices;
* ``{"slice": [start, stop]}``: ``obs[start:stop]``;
* ``"info:KEY"`` or ``{"info_key": KEY}``: ``info[KEY]`` of every step (e.g. ``"info:global_state"``);
* ``"fn:NAME"`` or ``{"function": NAME}``: a callable registered with :func:`register_feature_fn`.

Temporal context (paper Sec. 5.2: "we stack the recent 4 global states") is added by
:func:`stack_recent`, which concatenates the last ``k`` feature vectors, oldest first.
"""

from __future__ import annotations

from typing import Any, Callable, Dict, List, Optional, Sequence

import numpy as np

#: fn(observations: (T, *obs_shape) ndarray, infos: list of T dicts) -> (T, d) ndarray.
FeatureFn = Callable[[np.ndarray, Sequence[dict]], np.ndarray]

_FEATURE_FNS: Dict[str, FeatureFn] = {}

_KINDS = ("observation", "indices", "slice", "info_key", "function")


def register_feature_fn(name: str, fn: FeatureFn) -> None:
    """Registers ``fn`` so configs can name it as ``"fn:<name>"`` (register it in every process,
    e.g. at import time of the module that defines it)."""
    if not callable(fn):
        raise TypeError(f"register_feature_fn({name!r}, ...): {fn!r} is not callable; pass a function.")
    _FEATURE_FNS[name] = fn


def registered_feature_fns() -> list:
    """The names registered with :func:`register_feature_fn` in this process, sorted."""
    return sorted(_FEATURE_FNS)


class FeatureSpec:
    """Parsed, validated form of a ``diversity_features`` value (see the module docstring)."""

    def __init__(self, value: Any = None):
        self.kind, self.arg = self._parse(value)

    @staticmethod
    def _parse(value: Any):
        if isinstance(value, FeatureSpec):
            return value.kind, value.arg
        if value is None or value == "observation":
            return "observation", None
        if isinstance(value, str):
            prefix, _, rest = value.partition(":")
            if prefix == "info" and rest:
                return "info_key", rest
            if prefix == "fn" and rest:
                return "function", rest
        elif (
            isinstance(value, (list, tuple))
            and value
            and all(isinstance(i, (int, np.integer)) and not isinstance(i, bool) for i in value)
        ):
            negative = [int(i) for i in value if i < 0]
            if negative:
                # numpy would count them from the end: [-5] would silently select some other dimension.
                raise ValueError(
                    f"diversity_features={list(value)!r} is invalid: index {negative[0]} is negative, and "
                    "feature indices count from the start of the flattened observation. Fix: use indices "
                    ">= 0 (for the last k dimensions of a d-dim observation: d - k, ..., d - 1)."
                )
            return "indices", [int(i) for i in value]
        elif isinstance(value, dict) and len(value) == 1:
            ((kind, arg),) = value.items()
            if (
                kind == "slice"
                and isinstance(arg, (list, tuple))
                and len(arg) == 2
                and all(isinstance(i, (int, np.integer)) and not isinstance(i, bool) for i in arg)
            ):
                start, stop = int(arg[0]), int(arg[1])
                if 0 <= start < stop:
                    return "slice", [start, stop]
            elif kind == "indices":
                return FeatureSpec._parse(list(arg))
            elif kind == "info_key" and isinstance(arg, str):
                return "info_key", arg
            elif kind == "function" and isinstance(arg, str):
                return "function", arg
            elif kind == "observation" and arg is None:
                return "observation", None
        raise ValueError(
            f"diversity_features={value!r} is not a feature spec. Fix: use None (whole observation), a "
            "non-empty list of observation indices >= 0 such as [0, 1], {'slice': [start, stop]} "
            "with ints 0 <= start < stop, 'info:KEY' (e.g. 'info:global_state'), or 'fn:NAME' for a function "
            "registered with rllib_sipo.diversity.features.register_feature_fn."
        )

    def to_dict(self) -> Dict[str, Any]:
        """JSON-able canonical form, stored in archive metadata."""
        return {"kind": self.kind, "arg": self.arg}

    @classmethod
    def from_dict(cls, d: Dict[str, Any]) -> "FeatureSpec":
        spec = cls.__new__(cls)
        if d.get("kind") not in _KINDS:
            raise ValueError(f"Feature spec {d!r} has an unknown kind; expected one of {_KINDS}.")
        spec.kind, spec.arg = d["kind"], d.get("arg")
        return spec

    def __eq__(self, other) -> bool:
        return isinstance(other, FeatureSpec) and self.to_dict() == other.to_dict()

    def __repr__(self) -> str:
        return f"FeatureSpec({self.to_dict()})"

    def check_fits(self, observation_dim: int) -> None:
        """Raises ``IndexError`` if the indices or the slice reach past a flattened observation of
        ``observation_dim`` dims (checked by the CLI against the env before training, and on every extract)."""
        if self.kind == "indices" and max(self.arg) >= observation_dim:
            raise IndexError(
                f"diversity_features={self.arg}: index {max(self.arg)} is out of range for observations of "
                f"{observation_dim} dims. Fix: use indices in [0, {observation_dim - 1}]."
            )
        if self.kind == "slice" and self.arg[1] > observation_dim:
            raise IndexError(
                f"diversity_features={{'slice': {self.arg}}}: stop {self.arg[1]} exceeds the observation's "
                f"{observation_dim} dims. Fix: use stop <= {observation_dim}."
            )

    @property
    def uses_infos(self) -> bool:
        return self.kind in ("info_key", "function")

    def extract(self, observations: Any, infos: Optional[Sequence[dict]] = None) -> np.ndarray:
        """Per-timestep features, shape ``(T, d)`` float32, from T observations (and their infos)."""
        if self.kind == "info_key":
            if infos is None:
                raise ValueError(f"Feature spec 'info:{self.arg}' needs the episode infos, but none were given.")
            try:
                rows = [np.asarray(info[self.arg], dtype=np.float32).reshape(-1) for info in infos]
            except KeyError:
                raise KeyError(
                    f"diversity_features='info:{self.arg}': an env info dict has no key {self.arg!r} "
                    f"(keys: {sorted(next((i for i in infos if self.arg not in i), {}).keys())}). "
                    "Make the env put it into every info dict, including the one returned by reset()."
                ) from None
            return np.stack(rows) if rows else np.zeros((0, 0), np.float32)
        if self.kind == "function":
            if self.arg not in _FEATURE_FNS:
                raise KeyError(
                    f"diversity_features='fn:{self.arg}': no function registered under {self.arg!r} "
                    f"(registered: {sorted(_FEATURE_FNS)}). Call "
                    "rllib_sipo.diversity.features.register_feature_fn(name, fn) in every process first."
                )
            out = np.asarray(_FEATURE_FNS[self.arg](np.asarray(observations), list(infos or [])), np.float32)
            return out.reshape(out.shape[0], -1)
        obs = np.asarray(observations, dtype=np.float32)
        flat = obs.reshape(obs.shape[0], -1)
        if self.kind == "observation":
            return flat
        self.check_fits(flat.shape[1])
        if self.kind == "indices":
            return flat[:, self.arg]
        start, stop = self.arg
        return flat[:, start:stop]


def stack_recent(features: np.ndarray, k: int, first_target: int = 0) -> np.ndarray:
    """Rows ``first_target..n-1`` of ``features`` (shape ``(n, d)``), each concatenated with its
    ``k - 1`` predecessors (oldest first), giving ``(n - first_target, k * d)``.

    Predecessors before row 0 repeat row 0 (edge padding): at the start of an episode the "recent
    states" are the initial state. ``k = 1`` returns the rows unchanged.
    """
    n, d = features.shape
    if k < 1:
        raise ValueError(f"state_stack={k} must be >= 1 (1 = no stacking).")
    if not 0 <= first_target <= n:
        raise ValueError(f"first_target={first_target} must lie in [0, {n}].")
    if k == 1:
        return features[first_target:]
    rows = np.arange(first_target, n)[:, None] + np.arange(-(k - 1), 1)[None, :]
    return features[np.clip(rows, 0, None)].reshape(n - first_target, k * d)


def episode_state_features(episode, spec: FeatureSpec, k: int) -> np.ndarray:
    """Stacked features of every state of an episode (chunk) with T steps: ``s_0 .. s_T``, ``(T + 1, D)``.

    SIPO scores row ``t + 1`` for step ``t`` (the state that action ``a_t`` led to), so the final,
    e.g. landmark-touching, state is always scored; row 0 is kept for the temporal-difference WD
    reward. The episode's lookback buffer supplies the ``k - 1`` predecessors of a chunk's first
    states (``SIPOConfig`` keeps ``episode_lookback_horizon >= state_stack - 1``).
    """
    obs_buffer = episode.observations
    lookback = obs_buffer.lookback
    observations = obs_buffer.data
    infos: Optional[List[dict]] = None
    if spec.uses_infos:
        infos = list(episode.infos.data)
        if episode.infos.lookback != lookback or len(infos) != len(observations):
            raise ValueError(
                f"Episode infos ({len(infos)} entries, lookback {episode.infos.lookback}) and "
                f"observations ({len(observations)} entries, lookback {lookback}) are not aligned; "
                "SIPO needs one info dict per observation, as RLlib's env runners record them."
            )
    features = spec.extract(observations, infos)
    return stack_recent(features, k, first_target=lookback)


def minmax_bounds(feature_sets: Sequence[np.ndarray]):
    """Per-column (low, high) over the union of feature arrays (the archives, in SIPO)."""
    stacked = np.concatenate([np.asarray(f, dtype=np.float32) for f in feature_sets], axis=0)
    return stacked.min(axis=0), stacked.max(axis=0)


def minmax_normalize(x, low, high):
    """Maps ``[low, high]`` to ``[-1, 1]`` per column (authors' code); constant columns map to 0.

    Works on numpy arrays and torch tensors alike. States outside the bounds map outside [-1, 1],
    which is what novelty should do.
    """
    span = high - low
    safe_span = span + (span <= 0) * 1.0
    return (2.0 * (x - low) / safe_span - 1.0) * (span > 0)
