"""Shared fixtures: the paper's vehicle and small simulation helpers."""

from __future__ import annotations

import os

# Rendering needs the GL backend chosen before mujoco is first imported.
os.environ.setdefault("MUJOCO_GL", "egl")

import pytest

from models.linear import FullCarLinear
from models.params import VehicleParams


@pytest.fixture(scope="session")
def params() -> VehicleParams:
    return VehicleParams.paper()


@pytest.fixture(scope="session")
def linear(params: VehicleParams) -> FullCarLinear:
    return FullCarLinear(params)
