"""The closed-loop simulator."""

from cadc.sim.result import SimStatus, SimulationResult
from cadc.sim.simulator import simulate

__all__ = ["SimStatus", "SimulationResult", "simulate"]
