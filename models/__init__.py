"""The plant: vehicle parameters, the analytic linear model, the MJCF model, damper devices.

Nothing here knows about controllers, time stepping or files (except
:meth:`VehicleParams.from_toml`).
"""

from models.conventions import COORDS, CORNERS, Coord, Corner
from models.linear import FullCarLinear, Mode
from models.mjcf import NAMES, build_mjcf
from models.params import VehicleParams

__all__ = [
    "COORDS",
    "CORNERS",
    "NAMES",
    "Coord",
    "Corner",
    "FullCarLinear",
    "Mode",
    "VehicleParams",
    "build_mjcf",
]
