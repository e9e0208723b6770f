"""The learner: BDPI with advice (paper sections 3 and 4), its equations, both training
loops (the fused JAX loop for Five Rooms, ``learn`` for any Gymnasium environment), trained
agents and their checkpoints. See docs/learner.md.

The names below are imported on first use, so that a JAX-free module of the package (the
episode schema ``episodes``, the configuration ``config``) is read without starting JAX."""

from __future__ import annotations

import importlib

# public name -> module that defines it
_EXPORTS = {
    "Agent": "agent",
    "BDPIConfig": "config",
    "advice_table": "advice",
    "best_advisor": "advice",
    "combine_advisors": "equations",
    "corrected_actor_target": "equations",
    "evaluate": "evaluation",
    "learn": "generic",
    "load_agent": "agent",
    "make_train": "train",
    "make_trainer": "train",
    "shape_policy": "equations",
}

__all__ = sorted([*_EXPORTS, "equations"])


def __getattr__(name: str):
    if name == "equations":
        return importlib.import_module(f"{__name__}.equations")
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
