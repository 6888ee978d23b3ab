"""Optimal control: the direct-collocation transcription and the problem builders."""

from bmvsa_ocp.ocp.collocation import (
    CollocationScheme,
    CollocationSolution,
    DirectCollocation,
    OcpData,
    OcpStructure,
)

__all__ = [
    "CollocationScheme",
    "CollocationSolution",
    "DirectCollocation",
    "OcpData",
    "OcpStructure",
]
