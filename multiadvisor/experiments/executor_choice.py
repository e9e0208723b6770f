"""A study's executor by name: ``local`` (``executors.LocalExecutor``, in this process) or
``ray`` (``ray_executor.RayExecutor``, a Ray cluster). Apart from both so that neither
executor module imports the other's."""

from __future__ import annotations

from typing import Any

from .executors import LocalExecutor


def make_executor(name: str = "local", **options) -> Any:
    """``local`` or ``ray`` (options: address, num_cpus, num_gpus, max_retries)."""
    if name == "local":
        if any(v is not None for v in options.values()):
            given = ", ".join(k for k, v in options.items() if v is not None)
            raise ValueError(f"the local executor takes no options; got {given} (they are for --executor ray)")
        return LocalExecutor()
    if name == "ray":
        from .ray_executor import RayExecutor

        return RayExecutor(**{k: v for k, v in options.items() if v is not None})
    raise ValueError(f"unknown executor {name!r}; choose local or ray")
