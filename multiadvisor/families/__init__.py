"""Task families (``base.TaskFamily``) and the registry of the built-in ones:
``five_rooms`` (the paper's), ``offices`` (differently furnished offices) and
``frozen_lake`` (Gymnasium's FrozenLake maps, stepping through Gymnasium)."""

from .base import TaskFamily, best_member, family_names, get_family, register_family
from .five_rooms import FiveRoomsFamily
from .frozen_lake import FrozenLakeFamily
from .offices import OfficesFamily

register_family(FiveRoomsFamily, "five_rooms")
register_family(OfficesFamily, "offices")
register_family(FrozenLakeFamily, "frozen_lake")

__all__ = [
    "FiveRoomsFamily",
    "FrozenLakeFamily",
    "OfficesFamily",
    "TaskFamily",
    "best_member",
    "family_names",
    "get_family",
    "register_family",
]
