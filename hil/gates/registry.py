"""The gate registry: names mapped to lazily imported classes (like python-can's ``BACKENDS``).

The order is the order of gates.md's table, and the order of every gate
table the bench prints or writes.
"""

from __future__ import annotations

import importlib

from hil.errors import ConfigError
from hil.gates.base import Gate

GATES: dict[str, tuple[str, str]] = {
    "cutoff_command": ("hil.gates.cutoff", "CutoffCommand"),
    "cutoff_torque": ("hil.gates.cutoff", "CutoffTorque"),
    "reengage_hysteresis": ("hil.gates.cutoff", "ReengageHysteresis"),
    "current_cap": ("hil.gates.current", "CurrentCap"),
    "derating": ("hil.gates.current", "Derating"),
    "winding_limit": ("hil.gates.thermal", "WindingLimit"),
    "sensor_timeout_reaction": ("hil.gates.sensor", "SensorTimeoutReaction"),
    "fault_reaction": ("hil.gates.faults", "FaultReaction"),
    "fault_tolerance": ("hil.gates.faults", "FaultTolerance"),
    "fault_latch": ("hil.gates.faultlatch", "FaultLatch"),
    "run_on": ("hil.gates.legal", "RunOn"),
    "brake_cutoff": ("hil.gates.brake", "BrakeCutoff"),
    "pedal_only_assist": ("hil.gates.legal", "PedalOnlyAssist"),
    "activation": ("hil.gates.legal", "Activation"),
    "walk_assist": ("hil.gates.walk", "WalkAssist"),
    "cutoff_tolerance": ("hil.gates.legal", "CutoffTolerance"),
    "assist_ratio": ("hil.gates.ratio", "AssistRatio"),
    "e2e_integrity": ("hil.gates.comms", "E2EIntegrity"),
    "command_timing": ("hil.gates.comms", "CommandTiming"),
    "energy_audit": ("hil.gates.energy", "EnergyAudit"),
    "bench_health": ("hil.gates.bench", "BenchHealth"),
}

GATE_NAMES: tuple[str, ...] = tuple(GATES)


def gate_class(name: str) -> type[Gate]:
    """The class of gate ``name``; ConfigError listing the valid names for an unknown one."""
    try:
        module_name, class_name = GATES[name]
    except KeyError:
        raise ConfigError(f"unknown gate {name!r}; valid gates: {', '.join(GATE_NAMES)}") from None
    cls: type[Gate] = getattr(importlib.import_module(module_name), class_name)
    return cls


def default_thresholds() -> dict[str, dict[str, float]]:
    """Every gate's default thresholds (``hil.scenario.load(known_gates=...)`` takes this)."""
    return {name: dict(gate_class(name).defaults) for name in GATE_NAMES}
