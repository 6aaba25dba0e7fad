"""The configuration's own documentation, read for the book: each field's docstring and
every choice the paper leaves to us (marked "(choice)"), as chapter 1 lists them."""

from __future__ import annotations

import ast
import inspect
from dataclasses import fields
from typing import Any

from lander import config
from lander.config import Config, load_config


def field_docs() -> dict[str, str]:
    """Dotted key -> the docstring written under that field in :mod:`lander.config`."""
    tree = ast.parse(inspect.getsource(config))
    sections = {
        f.type if isinstance(f.type, str) else f.type.__name__: f.name
        for f in fields(Config)
        if f.name not in ("preset", "scale_note")
    }
    out: dict[str, str] = {}
    for node in tree.body:
        if not (isinstance(node, ast.ClassDef) and node.name in sections):
            continue
        body = node.body
        for a, b in zip(body, body[1:], strict=False):
            if (
                isinstance(a, ast.AnnAssign)
                and isinstance(a.target, ast.Name)
                and isinstance(b, ast.Expr)
                and isinstance(b.value, ast.Constant)
                and isinstance(b.value.value, str)
            ):
                out[f"{sections[node.name]}.{a.target.id}"] = " ".join(b.value.value.split())
    return out


def documented_choices(cfg: Config | None = None) -> list[dict[str, Any]]:
    """Every leaf marked "(choice)": where the paper is silent and this project chose.

    Returns dicts with ``key``, ``value`` (in ``cfg``, default the paper preset) and ``doc``.
    """
    cfg = cfg or load_config("paper")
    rows = []
    for key, doc in field_docs().items():
        if "(choice)" in doc:
            section, leaf = key.split(".")
            rows.append(
                {
                    "key": key,
                    "value": getattr(getattr(cfg, section), leaf),
                    "doc": doc.replace("(choice) ", ""),
                }
            )
    return rows
