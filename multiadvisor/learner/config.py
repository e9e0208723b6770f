"""BDPIConfig: every hyper-parameter of the learner, defaults from docs/design.md section 3."""

from __future__ import annotations

import dataclasses
import json
import math
import numbers
from typing import Literal

import numpy as np

BACKENDS = ("tabular", "neural")
INITS = ("glorot", "torch")
TRUNCATIONS = ("bootstrap", "terminal")
INT32_MAX = 2**31 - 1
SEED_LIMIT = 2**32  # seeds are 32-bit: 0 .. 2**32 - 1

_REAL_FIELDS = ("critic_lr", "actor_lr", "discount", "adam_lr", "actor_adam_scale", "adam_eps", "correction_eps",
                "tabular_init_scale", "tabular_init_offset")
#: fields written by ``to_json`` only when they differ from their default, so that stores and
#: checkpoints written before the field existed keep their definitions
_OMITTED_AT_DEFAULT = ("init", "truncation", "actor_adam_scale", "tabular_init_offset", "network_biases")


def check_seed(seed, what: str = "seed") -> int:
    """``seed`` as an int in 0 .. 2**32 - 1, or a ValueError naming ``what``."""
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or not 0 <= seed < SEED_LIMIT:
        raise ValueError(f"{what} must be an integer in 0 .. 2**32 - 1, got {seed!r}")
    return int(seed)


def check_positive(value, what: str) -> int:
    """``value`` as an int in 1 .. 2**31 - 1 (a count: episodes, steps; counted in int32 on
    the device), or a ValueError naming ``what``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise ValueError(f"{what} must be a positive integer, got {value!r}")
    if value > INT32_MAX:
        raise ValueError(f"{what} must be at most 2**31 - 1, got {value!r}")
    return int(value)


def check_flag(value, what: str) -> bool:
    """``value`` as a bool: True or False (NumPy's too), or a TypeError naming ``what``."""
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{what} must be True or False, got {value!r}")
    return bool(value)


def check_rho(rho, what: str = "rho") -> float:
    """rho (Eq. 7) as a Python float: a Python, NumPy or JAX number in [0, 1]. TypeError for a
    bool, a string or anything that is not one number; ValueError outside [0, 1] (NaN included).
    ``what`` names it in the message (``--rho`` on a command line)."""
    dtype = getattr(rho, "dtype", None)
    if dtype is None:
        real = isinstance(rho, numbers.Real) and not isinstance(rho, bool)
    else:  # a NumPy or JAX number: one value of an integer or floating type (kind "V": the
        # ml_dtypes types JAX uses, bfloat16, float8 ..., int4 and uint4)
        kind, name = getattr(dtype, "kind", ""), getattr(dtype, "name", "")
        extension = kind == "V" and ("float" in name or name.startswith(("int", "uint")))
        real = getattr(rho, "shape", None) == () and (kind in ("i", "u", "f") or extension)
    if not real:  # a bool, a string, a complex number, a timedelta, an array of several numbers ...
        raise TypeError(f"{what} must be a number in [0, 1] (Eq. 7), got {type(rho).__name__} {rho!r}")
    try:
        value = float(rho)
    except OverflowError:
        raise ValueError(f"{what} must lie in [0, 1] (Eq. 7), got {rho!r}") from None
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"{what} must lie in [0, 1] (Eq. 7), got {value!r}")
    return value + 0.0  # -0.0 as 0.0: one label a value


@dataclasses.dataclass(frozen=True)
class BDPIConfig:
    """Bootstrapped Dual Policy Iteration with advice (paper sections 3.2, 4.1, 5.2)."""

    backend: Literal["tabular", "neural"] = "tabular"
    """Function approximator behind the actor and critics: tables or the paper's networks."""
    num_critics: int = 8
    """N_c: critics, every one trained every time-step (paper 5.2)."""
    critic_iterations: int = 4
    """N_t: Clipped-DQN iterations per critic per step, swapping Q^A and Q^B before each."""
    critic_lr: float = 0.2
    """alpha: the step toward the target in Eq. 1 (BDPI reference code default)."""
    actor_lr: float = 0.05
    """lambda: the actor learning rate of Eq. 2 (paper 3.2)."""
    discount: float = 0.999
    """gamma."""
    buffer_size: int = 20_000
    """Replay buffer: the most recent transitions kept."""
    batch_size: int = 256
    """Transitions sampled anew for each critic at each step; learning starts once the
    buffer holds one batch."""
    hidden_units: int = 256
    """Neural backend: one hidden layer of tanh units."""
    adam_lr: float = 1e-4
    """Neural backend: Adam learning rate for actor and critics."""
    actor_adam_scale: float = 1.0
    """Neural backend: the actor's Adam rate is ``adam_lr`` times this (the paper gives 1e-4
    for actor and critics alike; the original BDPI code scales the actor's by 0.1)."""
    adam_eps: float = 1e-8
    """Neural backend: Adam epsilon (optax default)."""
    gradient_steps: int = 10
    """Neural backend: Adam steps on the mean squared error per fit."""
    init: Literal["glorot", "torch"] = "glorot"
    """Neural backend: initial weights. 'glorot': Glorot-uniform weights, zero biases;
    'torch': PyTorch's ``nn.Linear`` default, which the original BDPI code uses: weights and
    biases uniform in +-1/sqrt(fan_in)."""
    network_biases: bool = True
    """Neural backend: the networks' biases (the hidden layer's b1, the output's b2) learn,
    as in the paper's networks. False keeps them at 0: with one-hot inputs they are the only
    parameters every state shares besides the output weights, so fits on the visited states
    move them, and with them the values of states never visited (docs/learner.md)."""
    truncation: Literal["bootstrap", "terminal"] = "bootstrap"
    """What the critics make of an episode cut off after its last step (Five Rooms: 500):
    'bootstrap': not an end, V(s') is bootstrapped as after any other step; 'terminal': an
    end like the goal, V(s') = 0, as the original BDPI code stores it (the last transition
    of every episode has no next state there)."""
    correction_eps: float = 1e-6
    """epsilon of the learning correction (Eq. 6)."""
    tabular_init_scale: float = 1e-4
    """Tabular backend: initial Q-values are uniform in [-scale, scale], which breaks the
    ties of Gamma(Q) at random (docs/design.md section 5). 0 gives zero tables, whose
    greedy targets all go to action 0 until rewards differ (kept to show that failure)."""
    tabular_init_offset: float = 0.0
    """Tabular backend: added to every initial Q-value (the tables start uniform in [offset -
    scale, offset + scale]). 0 starts them above the values of Five Rooms' step costs, so an
    action not yet tried stays greedy (docs/design.md section 5); -1 / (1 - discount), the
    value of paying the step cost for ever, starts them at or below every true value."""

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        if self.init not in INITS:
            raise ValueError(f"init must be one of {INITS}, got {self.init!r}")
        if not isinstance(self.network_biases, (bool, np.bool_)):
            raise ValueError(f"network_biases must be True or False, got {self.network_biases!r}")
        object.__setattr__(self, "network_biases", bool(self.network_biases))
        if self.truncation not in TRUNCATIONS:
            raise ValueError(f"truncation must be one of {TRUNCATIONS}, got {self.truncation!r}")
        # NumPy numbers (and Fractions ...) are stored as Python ones: the config's JSON and
        # its equality with the config read back from it need plain int and float
        for name in ("num_critics", "critic_iterations", "buffer_size", "batch_size", "hidden_units", "gradient_steps"):
            object.__setattr__(self, name, check_positive(getattr(self, name), name))  # int32 on the device
        for name in _REAL_FIELDS:  # a string or a bool is no rate (True would pass as 1.0)
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise ValueError(f"{name} must be a number, got {value!r}")
            try:
                as_float = float(value)
            except OverflowError:  # an int beyond float's range
                raise ValueError(f"{name} must be a finite number, got {value!r}") from None
            if type(value) is not int:  # a Python int stays one: its JSON is that of stores written before
                object.__setattr__(self, name, int(value) if isinstance(value, numbers.Integral) else as_float)
        if self.batch_size > self.buffer_size:
            raise ValueError(f"batch_size ({self.batch_size}) must not exceed buffer_size ({self.buffer_size})")
        for name in ("critic_lr", "actor_lr", "discount"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1], got {value!r}")
        # the device computes in float32: a value beyond its range is inf there, and a rate below
        # its smallest normal number is flushed to 0 by XLA's CPU code (a division by an epsilon of 0)
        low, high = float(np.finfo(np.float32).tiny), float(np.finfo(np.float32).max)
        for name in ("adam_lr", "actor_adam_scale", "adam_eps", "correction_eps"):
            value = getattr(self, name)
            if not 0.0 < value < math.inf:
                raise ValueError(f"{name} must be positive and finite, got {value!r}")
            if not low <= value <= high:
                raise ValueError(f"{name} must lie in float32's normal range, {low:.3g} .. {high:.3g}, got {value!r}")
        if not 0.0 <= self.tabular_init_scale < math.inf:
            raise ValueError(f"tabular_init_scale must be >= 0 and finite, got {self.tabular_init_scale!r}")
        if not math.isfinite(self.tabular_init_offset):
            raise ValueError(f"tabular_init_offset must be finite, got {self.tabular_init_offset!r}")
        for name in ("tabular_init_scale", "tabular_init_offset"):
            if abs(getattr(self, name)) > high:
                raise ValueError(f"{name} must be finite in float32 (at most {high:.3g} in size), got {getattr(self, name)!r}")

    def to_json(self) -> str:
        data = dataclasses.asdict(self)
        defaults = {f.name: f.default for f in dataclasses.fields(self)}
        for name in _OMITTED_AT_DEFAULT:
            if data[name] == defaults[name]:
                del data[name]
        return json.dumps(data, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "BDPIConfig":
        if not isinstance(text, (str, bytes, bytearray)):
            raise TypeError(f"BDPIConfig.from_json takes JSON text, got {type(text).__name__}"
                            + (" (for a dict of fields: BDPIConfig(**fields))" if isinstance(text, dict) else ""))
        data = json.loads(text)
        if not isinstance(data, dict):
            raise ValueError(f"a BDPIConfig's JSON is an object of its fields, got {type(data).__name__} {text!r:.80}")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown BDPIConfig fields {sorted(unknown)}")
        return cls(**data)
