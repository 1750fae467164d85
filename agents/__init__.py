"""agents: controllers (PID, LQR/LQG, random, zero, SB3 policies), training, evaluation,
robustness sweeps and the ``kambara`` CLI (see docs/agents.md)."""

from agents.controllers import (
    Controller,
    LQGController,
    LQRController,
    PIDController,
    RandomController,
    ZeroController,
)

__all__ = ["Controller", "LQGController", "LQRController", "PIDController",
           "RandomController", "ZeroController"]
