"""Hashes of a configuration: what makes an artifact current.

Every resolved :class:`lander.config.Config` has a stable hash over its content
(:func:`config_hash`), and each stage a hash of only the sections it depends on
(:func:`section_hash`), so that changing, say, the Pareto grid does not make the
pretraining stale. Fields added after artifacts were shipped are left out at the value the
code had before them (:data:`HASH_LEGACY_VALUES`).
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

from lander.config import Config


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)


def config_hash(cfg: Config) -> str:
    """Stable 16-hex-digit hash of the whole configuration except ``run`` (how it runs)."""
    d = cfg.to_dict()
    d.pop("run")
    return hashlib.sha256(_canonical(d).encode()).hexdigest()[:16]


#: Fields added to a section after artifacts that depend on it were shipped, with the value
#: the code already used before the field existed (JSON form). A field at that value is left
#: out of its section's hash, so adding it does not make a shipped stage stale; any other
#: value enters the hash, because the computation changed. Add a field here, at the value
#: the code had, whenever a field is added to a section whose stages are shipped.
HASH_LEGACY_VALUES: dict[str, Any] = {
    "demos.track_kp": 0.05,
    "demos.track_kd": 0.3,
    "demos.brake_floor_altitude": 5.0,
    "demos.vt_gain": 2.0,
    "demos.ipopt_mu_init": 1e-2,
    "demos.ipopt_mu_strategy": "monotone",
    "demos.ipopt_tol": 1e-6,
    "demos.ipopt_acceptable_tol": 1e-4,
    "demos.ipopt_acceptable_iter": 15,
    "demos.ipopt_max_iter": 2000,
    "demos.ipopt_linear_solver": "mumps",
    "demos.ipopt_retry_mu_init": [1e-3, 1e-2],
    "dqn.td_target": "taken_action",
    "demos.tracking": "closed_loop",
    "dqn.double_q": False,
    "dqn.per_sample": False,
    "dqn.per_sample_chunks": 8,
    "dqn.optimizer": "rmsprop",
    "dqn.init": "glorot",
    "dqn.timeout_terminal": False,
    "dqn.loss_reduction": "mean",
    "dqn.clip_norm": 0.0,
    "dqn.sample_replacement": True,
    "demos.region_demos": 0,
    "demos.region_v_i": [-75.0, -60.0],
    "sensitivity.protocol_variants": [],
}


def _hashed_section(name: str, values: dict[str, Any]) -> dict[str, Any]:
    """A section's values as they enter the hash: legacy fields at their legacy value out."""
    out = {}
    for key, value in values.items():
        dotted = f"{name}.{key}"
        plain = json.loads(_canonical(value))
        if dotted in HASH_LEGACY_VALUES and plain == HASH_LEGACY_VALUES[dotted]:
            continue
        out[key] = value
    return out


def section_hash(cfg: Config, sections: tuple[str, ...]) -> str:
    """Stable hash of the named sections only (what one stage depends on); fields of
    :data:`HASH_LEGACY_VALUES` at their legacy value are left out."""
    d = cfg.to_dict()
    sub = {s: _hashed_section(s, d[s]) for s in sorted(sections)}
    return hashlib.sha256(_canonical(sub).encode()).hexdigest()[:16]
