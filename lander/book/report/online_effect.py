"""How much the online updates change (chapter 6, and the note of the report's Figures 5-6
claim): the online-updated agent's evaluation flights against the offline-updated one's,
which start every episode from the same weights, and ||A||_F before and after the offline
updates that the online ones continue from."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from lander import artifacts
from lander.analysis.metrics import same_flights
from lander.config import Config
from lander.pipeline import stages


def online_effect(
    cfg: Config, root: Path | None = None, *, evaluate: pd.DataFrame | None = None
) -> dict[str, Any]:
    """The evaluate stage's online- against offline-updated flights: ``n`` episodes,
    ``identical`` flights (:func:`lander.analysis.metrics.same_flights`), and over those
    that differ the median absolute change of the terminal ij-position (m), k-velocity (m/s)
    and fuel (kg); ``A_after`` (||A||_F after the offline episodes, offline_state.npz) and
    ``A_init`` and ``A_init_label`` (||A||_F as this preset's initialisation gives it for the
    same agent and A seed, and that initialisation's name, from the init-study stage when
    it is current, else None). ``evaluate``: the evaluate stage's records when the caller
    has read them already."""
    ev = stages.load_records(cfg, "evaluate", root) if evaluate is None else evaluate
    off, on = (
        ev[ev["agent"] == a].sort_values("episode") for a in ("offline_updated", "online_updated")
    )
    same = same_flights(off, on)
    moved = {
        col: float(np.median(np.abs(on[col].to_numpy() - off[col].to_numpy())[~same]))
        if (~same).any()
        else None
        for col in ("ij_position", "k_velocity", "fuel_used")
    }
    state = artifacts.load_npz(stages.require_current(cfg, "offline", root) / "offline_state.npz")
    init = {}
    if stages.stage_status(cfg, "init-study", root)["current"]:
        study = artifacts.load_json(stages.stage_path(cfg, "init-study", root) / "study.json")
        init = next((v for v in study["variants"].values() if v.get("is_config")), {})
    return {
        "n": int(len(same)),
        "identical": int(same.sum()),
        "moved": moved,
        "A_after": float(np.linalg.norm(state["A"])),
        "A_init": init.get("A_norm_fro"),
        "A_init_label": init.get("label"),
        "offline_episodes": cfg.evaluate.offline_episodes,
    }


def identical_note(effect: dict[str, Any]) -> str:
    """'the online-updated agent flies 460 of 500 evaluation episodes exactly as the
    offline-updated one (chapter 6)'."""
    return (
        f"the online-updated agent flies {effect['identical']} of {effect['n']} evaluation "
        "episodes exactly as the offline-updated one (chapter 6)"
    )
