"""Controllers: pure objects, an :class:`Observation` in, desired corner forces out.

They never touch ``MjData``; the same object drives the MuJoCo engine and the
linear model. :func:`make_controller` builds one by name
(:data:`CONTROLLER_NAMES`). What each one is and where it comes from:
``docs/controllers.md``.
"""

from controllers.add import ADDController, SHADDController
from controllers.base import Controller, CornerLaw, Observation
from controllers.fuzzy import PAPER_RULES, FuzzyController, FuzzySurface, MamdaniFIS
from controllers.lqr import LQRController, LQRWeights, design_lqr
from controllers.passive import PassiveController
from controllers.registry import CONTROLLER_NAMES, make_controller
from controllers.skyhook import GroundhookController, HybridController, SkyhookController

__all__ = [
    "CONTROLLER_NAMES",
    "PAPER_RULES",
    "ADDController",
    "Controller",
    "CornerLaw",
    "FuzzyController",
    "FuzzySurface",
    "GroundhookController",
    "HybridController",
    "LQRController",
    "LQRWeights",
    "MamdaniFIS",
    "Observation",
    "PassiveController",
    "SHADDController",
    "SkyhookController",
    "design_lqr",
    "make_controller",
]
