"""The grid worlds: Five Rooms with moving doors (docs/design.md section 2) and Offices.

``five_rooms`` is Five Rooms' pure-JAX functional core, ``paths`` its shortest paths,
``five_rooms_gym`` its Gymnasium class and ``render`` its pictures; ``offices``,
``offices_gym`` and ``offices_render`` are Offices' (its shortest paths in ``offices``);
``grid`` and ``grid_gym`` hold the mechanics both share, and ``jax_env`` the protocol of a
functional core that the fused training loop runs (each core's ``jax_env()`` gives one).
The task families built on them are in ``multiadvisor.families``. This package exports
Five Rooms' names; the Gymnasium ids ``multiadvisor/FiveRooms-v0`` and
``multiadvisor/Offices-v0`` are registered by the package's ``__init__``, which Python runs
before this one.
"""

from multiadvisor.envs.five_rooms import (
    ACTION_NAMES,
    DOOR_COLUMNS,
    DOWN,
    GOAL,
    GOAL_CELL,
    GOAL_REWARD,
    LEFT,
    MAX_STEPS,
    N_ACTIONS,
    N_CELLS,
    N_COLS,
    N_CONFIGURATIONS,
    N_DOOR_POSITIONS,
    N_ROWS,
    ORIGINAL_DOORS,
    RIGHT,
    START,
    START_CELL,
    STEP_REWARD,
    UP,
    EnvParams,
    EnvState,
    all_params,
    door_configurations,
    door_id,
    doors_from_id,
    make_params,
    params_from_doors,
    parse_doors,
    reset,
    step,
    transition_table,
    validate_action,
    validate_doors,
    wall_mask,
)
from multiadvisor.envs.five_rooms_gym import FiveRooms
from multiadvisor.envs.paths import (
    distances_to_goal,
    optimal_policy,
    optimal_return,
    shortest_path,
    shortest_path_length,
)

from multiadvisor import ENV_ID  # registered by the package's __init__ (one place)

__all__ = [
    "ACTION_NAMES",
    "DOOR_COLUMNS",
    "DOWN",
    "ENV_ID",
    "GOAL",
    "GOAL_CELL",
    "GOAL_REWARD",
    "LEFT",
    "MAX_STEPS",
    "N_ACTIONS",
    "N_CELLS",
    "N_COLS",
    "N_CONFIGURATIONS",
    "N_DOOR_POSITIONS",
    "N_ROWS",
    "ORIGINAL_DOORS",
    "RIGHT",
    "START",
    "START_CELL",
    "STEP_REWARD",
    "UP",
    "EnvParams",
    "EnvState",
    "FiveRooms",
    "all_params",
    "distances_to_goal",
    "door_configurations",
    "door_id",
    "doors_from_id",
    "make_params",
    "optimal_policy",
    "optimal_return",
    "params_from_doors",
    "parse_doors",
    "reset",
    "shortest_path",
    "shortest_path_length",
    "step",
    "transition_table",
    "validate_action",
    "validate_doors",
    "wall_mask",
]
