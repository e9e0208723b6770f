"""Advised BDPI: transfer RL across environment dynamics with multiple advisors.

The public API is imported lazily (``multiadvisor.X`` imports the module that defines X on
first use), so the command line and ``import multiadvisor`` stay fast. Importing the
package registers the Gymnasium ids ``multiadvisor/FiveRooms-v0`` and ``multiadvisor/Offices-v0``
and leaves XLA_FLAGS as they are: ``multiadvisor.use_all_cores()``, called before JAX starts,
gives the process the XLA settings of the command line (one CPU device per core;
docs/performance.md).
"""

from __future__ import annotations

import importlib

from multiadvisor._xla import apply_opt_in_from_environment, configure_compilation_cache, use_all_cores

apply_opt_in_from_environment()  # only with MULTIADVISOR_USE_ALL_CORES=1 (Ray workers)
configure_compilation_cache()

__version__ = "0.1.0"

ENV_ID = "multiadvisor/FiveRooms-v0"
OFFICES_ENV_ID = "multiadvisor/Offices-v0"


def _register() -> None:
    # Guarded so a reload neither warns nor fails; no max_episode_steps: the class
    # truncates itself at 500 steps, and a TimeLimit would be a second limit.
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(
            id=ENV_ID, entry_point="multiadvisor.envs.five_rooms_gym:FiveRooms", max_episode_steps=None
        )
    if OFFICES_ENV_ID not in gymnasium.registry:  # the same, with its own 250-step limit
        gymnasium.register(
            id=OFFICES_ENV_ID, entry_point="multiadvisor.envs.offices_gym:Offices", max_episode_steps=None
        )


_register()

# public name -> module that defines it
_EXPORTS = {
    "FiveRooms": "multiadvisor.envs",
    "Offices": "multiadvisor.envs.offices_gym",
    "door_configurations": "multiadvisor.envs",
    "optimal_return": "multiadvisor.envs",
    "shortest_path_length": "multiadvisor.envs",
    "BDPIConfig": "multiadvisor.learner",
    "shape_policy": "multiadvisor.learner",
    "combine_advisors": "multiadvisor.learner",
    "corrected_actor_target": "multiadvisor.learner",
    "evaluate": "multiadvisor.learner",
    "make_train": "multiadvisor.learner",
    "make_trainer": "multiadvisor.learner",
    "learn": "multiadvisor.learner",
    "load_agent": "multiadvisor.learner",
    "Agent": "multiadvisor.learner",
    "advice_table": "multiadvisor.learner",
    "best_advisor": "multiadvisor.learner",
}

__all__ = sorted(_EXPORTS) + ["ENV_ID", "OFFICES_ENV_ID", "__version__", "use_all_cores"]


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'multiadvisor' has no attribute {name!r}")


def __dir__():
    return __all__
