"""Fault variants of the reference controller, and the options they add up to.

Each variant is built to break one requirement of the acceptance gates, so the
bench can show that its gates catch the failure. A variant is selected on the
command line as ``--fault NAME`` or ``--fault NAME=VALUE``; several may be
combined. The control-law variants are plain :class:`control.law.LawParams`
changes, so every variant runs the very same code path as the reference.

| name                    | value (default)     | what it breaks                                   |
|-------------------------|---------------------|--------------------------------------------------|
| late-cutoff             | km/h (27.0)         | cuts assist at 27 km/h instead of 25.0 km/h      |
| slow-decay              | s (2.0)             | ramps the current down over 2 s after the cutoff |
| no-hysteresis           | -                   | re-engages right below 25.0 km/h                 |
| no-derate               | -                   | no thermal derating between 340 K and 360 K      |
| over-cap                | A (35.0)            | assist current cap 35 A instead of 28.57 A       |
| bad-crc                 | frames (50)         | one transmitted frame in 50 carries a wrong CRC  |
| stuck-counter           | -                   | the E2E alive counter never advances             |
| silent-after            | s of RUNNING (req.) | stops transmitting after that much sim time      |
| ignore-sensor-timeout   | -                   | keeps assisting on stale sensor values           |
| ignores-crc             | -                   | drives on sensor frames with a bad CRC           |
| ignores-counter         | -                   | drives on repeated and skipped alive counters    |
| overreacts              | ms (20)             | calls a sensor lost after 20 ms instead of 50 ms |
| recovers-early          | s (0.1)             | clears a comms fault after 0.1 s of valid frames |
| no-plausibility         | -                   | drives on a stuck or tampered sensor         |
| no-latch                | -                   | a latched fault clears 0.5 s after its cause |
| long-run-on             | s (1.0)             | holds assist 1 s after the rider stops pedalling |
| walk-overspeed          | km/h (9.0)          | walk assist drives the bike to 9 km/h, not 6     |
| assist-without-pedalling| Nm (5.0)            | a start assist below 2 km/h without pedal torque |
| ignores-system-enable   | -                   | assists with SystemEnable 0 or AssistLevel OFF   |
| ignores-brake           | -                   | keeps assisting with a cut-off brake lever pulled|
| eu-ratio-in-jp          | -                   | no JP assist-ratio ceiling in the JP profile     |

``MCU_Status.FirmwareVersion`` tells the variants apart in a report: the
reference reports :data:`FIRMWARE_REFERENCE` (0x0100); a variant of the first 15
entries of :data:`FAULTS` reports ``0x8000 | mask`` where bit ``i`` of ``mask`` is set
for the ``i``-th entry that is active; a controller with any later entry (the legal
variants) reports ``0xFF00 | i`` for the last such entry ``i`` (the summary's controller
command line names every variant).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from control.law import LawParams
from hil.controller.sensors import SENSOR_RECOVERY_MS, SENSOR_TIMEOUT_MS
from hil.errors import ConfigError

FIRMWARE_REFERENCE = 0x0100
FIRMWARE_VARIANT_FLAG = 0x8000


@dataclass(frozen=True)
class FaultKind:
    """One entry of the fault registry.

    ``default`` is the value used when none is given; ``takes_value`` False means
    the fault accepts no value; ``value_required`` True means it must be given.
    """

    name: str
    help: str
    takes_value: bool = False
    default: float | None = None
    value_required: bool = False
    unit: str = ""


FAULTS: tuple[FaultKind, ...] = (
    FaultKind("late-cutoff", "cut assist at VALUE km/h instead of 25.0", True, 27.0, unit="km/h"),
    FaultKind("slow-decay", "ramp the current down over VALUE s after the cutoff", True, 2.0,
              unit="s"),
    FaultKind("no-hysteresis", "re-engage assist right below the cutoff speed"),
    FaultKind("no-derate", "no thermal derating"),
    FaultKind("over-cap", "assist current cap VALUE A instead of 28.57 A", True, 35.0, unit="A"),
    FaultKind("bad-crc", "one transmitted frame in VALUE carries a wrong CRC (if it has one)",
              True, 50.0,
              unit="frames"),
    FaultKind("stuck-counter", "the E2E alive counter of every transmitted frame never advances"),
    FaultKind("silent-after", "stop transmitting after VALUE s of RUNNING sim time", True, None,
              value_required=True, unit="s"),
    FaultKind("ignore-sensor-timeout", "keep assisting on stale sensor values (no timeout FAULT)"),
    FaultKind("ignores-crc", "drive on sensor frames with a bad CRC (no E2E_ERROR for them)"),
    FaultKind("ignores-counter", "drive on repeated and skipped alive counters"),
    FaultKind("overreacts", "call a sensor lost after VALUE ms without a frame instead of 50",
              True, 20.0, unit="ms"),
    FaultKind("recovers-early", "clear a comms fault after VALUE s of valid frames instead of "
              "0.5", True, 0.1, unit="s"),
    FaultKind("no-plausibility", "evaluate no ICD 1.1 plausibility rule (drive on a stuck "
              "wheel speed)"),
    FaultKind("no-latch", "let a latched fault clear on its own once its cause is gone 0.5 s"),
    FaultKind("long-run-on", "hold assist VALUE s after the rider stops pedalling", True, 1.0,
              unit="s"),
    FaultKind("walk-overspeed", "walk assist drives the bike up to VALUE km/h", True, 9.0,
              unit="km/h"),
    FaultKind("assist-without-pedalling", "give a start assist of VALUE Nm below 2 km/h "
              "without pedal torque", True, 5.0, unit="Nm"),
    FaultKind("ignores-system-enable", "assist with SystemEnable 0 or AssistLevel OFF (as TOUR)"),
    FaultKind("ignores-brake", "keep assisting while a brake lever with a cut-off switch is "
              "pulled"),
    FaultKind("eu-ratio-in-jp", "no assist-ratio ceiling in the JP profile"),
)
MASK_BITS = 15  # the entries FirmwareVersion's mask can name (bit 15 is the variant flag)

_BY_NAME: dict[str, FaultKind] = {kind.name: kind for kind in FAULTS}


def fault_names() -> tuple[str, ...]:
    """The valid fault names, in registry order."""
    return tuple(kind.name for kind in FAULTS)


@dataclass(frozen=True)
class FaultSpec:
    """A selected fault variant with its value (None for faults that take none)."""

    name: str
    value: float | None = None

    def __str__(self) -> str:
        return self.name if self.value is None else f"{self.name}={self.value:g}"


def parse_fault(text: str) -> FaultSpec:
    """Parse ``NAME`` or ``NAME=VALUE``; a :class:`ConfigError` names what is wrong."""
    name, sep, raw_value = text.strip().partition("=")
    name = name.strip()
    kind = _BY_NAME.get(name)
    if kind is None:
        raise ConfigError(
            f"unknown fault {name!r}; valid faults: {', '.join(fault_names())}")
    if not sep:
        if kind.value_required:
            raise ConfigError(f"fault {name!r} needs a value: --fault {name}=<{kind.unit}>")
        return FaultSpec(name, kind.default)
    if not kind.takes_value:
        raise ConfigError(f"fault {name!r} takes no value (got {raw_value!r})")
    try:
        value = float(raw_value)
    except ValueError as exc:
        raise ConfigError(
            f"fault {name!r}: value {raw_value!r} is not a number ({kind.unit})") from exc
    if not math.isfinite(value) or value <= 0.0:
        raise ConfigError(f"fault {name!r}: value must be a positive number, got {raw_value!r}")
    if name == "bad-crc" and (value != int(value) or value < 1):
        raise ConfigError(f"fault 'bad-crc': value must be a whole number of frames >= 1, "
                          f"got {raw_value!r}")
    return FaultSpec(name, value)


def _text(spec: FaultSpec | str) -> str:
    if isinstance(spec, str):
        return spec
    return spec.name if spec.value is None else f"{spec.name}={spec.value!r}"


def firmware_version(specs: Sequence[FaultSpec]) -> int:
    """The ``FirmwareVersion`` a controller with these faults reports."""
    if not specs:
        return FIRMWARE_REFERENCE
    names = fault_names()
    indices = [names.index(spec.name) for spec in specs]
    later = [i for i in indices if i >= MASK_BITS]
    if later:
        return 0xFF00 | max(later)
    mask = 0
    for i in indices:
        mask |= 1 << i
    return FIRMWARE_VARIANT_FLAG | mask


@dataclass(frozen=True)
class ControllerOptions:
    """Everything that makes one controller variant differ from another.

    ``bad_crc_every``: every n-th transmitted frame gets a wrong CRC (0 = never);
    ``stuck_counter``: every transmitted frame carries alive counter 0;
    ``silent_after_s``: stop transmitting once RUNNING sim time reaches this (None = never);
    ``ignore_sensor_timeout``: a sensor timeout does not lead to FAULT;
    ``e2e_ignored``: the decode errors the controller drives on (``ignores-crc``,
    ``ignores-counter``); ``sensor_timeout_ms`` / ``sensor_recovery_ms``: the sensor
    monitor's timeout and recovery (``overreacts``, ``recovers-early``); ``plausibility``
    / ``latch``: the ICD 1.1 plausibility rules and the latch (``no-plausibility``,
    ``no-latch``); ``ratio_ceiling``: the JP assist-ratio ceiling in the JP profile
    (``eu-ratio-in-jp``). The legal variants' other changes are the law's
    (:class:`control.law.LawParams`).
    """

    law: LawParams = field(default_factory=LawParams)
    faults: tuple[FaultSpec, ...] = ()
    bad_crc_every: int = 0
    stuck_counter: bool = False
    silent_after_s: float | None = None
    ignore_sensor_timeout: bool = False
    e2e_ignored: frozenset[str] = frozenset()
    sensor_timeout_ms: float = SENSOR_TIMEOUT_MS
    sensor_recovery_ms: float = SENSOR_RECOVERY_MS
    plausibility: bool = True
    latch: bool = True
    ratio_ceiling: bool = True
    firmware_version: int = FIRMWARE_REFERENCE

    @classmethod
    def from_faults(cls, specs: Sequence[FaultSpec | str]) -> ControllerOptions:
        """Options for a controller with the given faults (strings are parsed).

        A :class:`FaultSpec` is checked like its text form: a missing value takes the
        default (or is an error where a value is required).
        """
        parsed = [parse_fault(_text(s)) for s in specs]
        seen: set[str] = set()
        for spec in parsed:
            if spec.name in seen:
                raise ConfigError(f"fault {spec.name!r} given more than once")
            seen.add(spec.name)
        law = LawParams()
        bad_crc_every = 0
        silent_after_s: float | None = None
        names = {spec.name for spec in parsed}
        values = {spec.name: spec.value for spec in parsed if spec.value is not None}
        if "late-cutoff" in values:
            law = dataclasses.replace(law, cutoff_kmh=values["late-cutoff"])
        if "slow-decay" in values:
            law = dataclasses.replace(law, cutoff_ramp_s=values["slow-decay"])
        if "no-hysteresis" in names:
            law = dataclasses.replace(law, hysteresis_kmh=0.0)
        if "no-derate" in names:
            law = dataclasses.replace(law, derate_enabled=False)
        if "over-cap" in values:
            law = dataclasses.replace(law, iq_cap_a=values["over-cap"])
        if "long-run-on" in values:
            law = dataclasses.replace(law, run_on_s=values["long-run-on"])
        if "walk-overspeed" in values:
            law = dataclasses.replace(law, walk_max_kmh=values["walk-overspeed"])
        if "assist-without-pedalling" in values:
            law = dataclasses.replace(law, start_torque_nm=values["assist-without-pedalling"])
        if "ignores-system-enable" in names:
            law = dataclasses.replace(law, obey_enable=False)
        if "ignores-brake" in names:
            law = dataclasses.replace(law, obey_brake=False)
        if "bad-crc" in values:
            bad_crc_every = int(values["bad-crc"])
        if "silent-after" in values:
            silent_after_s = values["silent-after"]
        if law.cutoff_kmh <= law.fade_start_kmh:
            raise ConfigError(f"fault 'late-cutoff': cutoff {law.cutoff_kmh:g} km/h must be "
                              f"above the fade start {law.fade_start_kmh:g} km/h")
        return cls(
            law=law,
            faults=tuple(parsed),
            bad_crc_every=bad_crc_every,
            stuck_counter="stuck-counter" in names,
            silent_after_s=silent_after_s,
            ignore_sensor_timeout="ignore-sensor-timeout" in names,
            e2e_ignored=frozenset(
                (("BAD_CRC",) if "ignores-crc" in names else ())
                + (("REPEATED_COUNTER", "SKIPPED_COUNTER") if "ignores-counter" in names
                   else ())),
            sensor_timeout_ms=values.get("overreacts", SENSOR_TIMEOUT_MS),
            sensor_recovery_ms=1000.0 * values.get("recovers-early", SENSOR_RECOVERY_MS / 1e3),
            plausibility="no-plausibility" not in names,
            latch="no-latch" not in names,
            ratio_ceiling="eu-ratio-in-jp" not in names,
            firmware_version=firmware_version(parsed),
        )
