"""Shared fixtures: the paper's vehicle and small simulation helpers."""

from __future__ import annotations

import os
import signal
from pathlib import Path

# Rendering needs the GL backend chosen before mujoco is first imported.
os.environ.setdefault("MUJOCO_GL", "egl")

import pytest

from helpers import CliResult
from models.linear import FullCarLinear
from models.params import VehicleParams


@pytest.fixture(scope="session")
def params() -> VehicleParams:
    return VehicleParams.paper()


@pytest.fixture(scope="session")
def linear(params: VehicleParams) -> FullCarLinear:
    return FullCarLinear(params)


@pytest.fixture()
def run_cli(capsys, monkeypatch):
    """``suspension ARGS`` in this process, from the repository root: a subprocess costs
    ~3 s of imports, and a patched run reaches a forked worker; SIGTERM's handler is
    restored after each call (the commands install their own)."""
    monkeypatch.chdir(Path(__file__).resolve().parents[1])

    def run(*args: str) -> CliResult:
        from sim.cli import main

        handler = signal.getsignal(signal.SIGTERM)
        capsys.readouterr()
        try:
            code = main(list(args))
        finally:
            signal.signal(signal.SIGTERM, handler)
        return CliResult(code, capsys.readouterr().err)

    return run
