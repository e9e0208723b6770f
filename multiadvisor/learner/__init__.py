"""The learner: BDPI with advice (paper sections 3 and 4), its equations, both training
loops (the fused JAX loop for Five Rooms, ``learn`` for any Gymnasium environment), trained
agents and their checkpoints. See docs/learner.md."""

from multiadvisor._xla import unroll_threefry_on_cpu

unroll_threefry_on_cpu()  # same random bits, faster on the CPU

from multiadvisor.learner import equations  # noqa: E402
from multiadvisor.learner.advice import advice_table, best_advisor  # noqa: E402
from multiadvisor.learner.agent import Agent, load_agent  # noqa: E402
from multiadvisor.learner.config import BDPIConfig  # noqa: E402
from multiadvisor.learner.equations import combine_advisors, corrected_actor_target, shape_policy  # noqa: E402
from multiadvisor.learner.generic import learn  # noqa: E402
from multiadvisor.learner.train import make_train, make_trainer  # noqa: E402

__all__ = [
    "Agent",
    "BDPIConfig",
    "advice_table",
    "best_advisor",
    "combine_advisors",
    "corrected_actor_target",
    "equations",
    "learn",
    "load_agent",
    "make_train",
    "make_trainer",
    "shape_policy",
]
