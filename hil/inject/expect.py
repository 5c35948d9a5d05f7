"""What the controller owes an injection: react (with which FaultCode) or tolerate.

``faults.md``'s "expected by default" column, on the run's binding
(:class:`hil.icdmap.IcdMap`): the roles say which messages are the 10 ms
sensor frames (``supervised``) and which is the HMI frame, so the rules hold
for any bound DBC. An injection's ``expect`` overrides the default. An
injection the rules leave open (a ``drop`` between the tolerated and the
reacted-to lengths, an E2E disturbance of a message no ICD rule supervises)
must say ``expect``: :func:`check_expectations` refuses it before the run.

The reaction's clock (``faults.md``: "when the clock starts") is the gate's
business (:mod:`hil.gates.faults`); here: the timeout a dropped message's
loss is detected after (:func:`timeout_s`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from hil.icdmap import SUPERVISED, IcdMap
from hil.inject.spec import FaultInjection, InjectionError

E2E_KINDS = frozenset({"crc", "counter_freeze", "counter_repeat", "counter_skip", "dlc",
                       "duplicate"})
RULE_KINDS = frozenset({"signal_freeze", "signal_value", "signal_offset", "signal_gain",
                        "signal_noise"})  # judged by the ICD 1.1 plausibility rules
LATCHED_CODES = frozenset({"SPEED_PLAUSIBILITY", "TORQUE_PLAUSIBILITY", "SIGNAL_INVALID"})

# icd.md: a 10 ms sensor frame missing for more than 50 ms, BENCH_HMI (20 ms) for more
# than 100 ms: five cycles of the message either way (faults.md's drop rule)
TIMEOUT_CYCLES = 5
# faults.md: a drop of a sensor frame >= 0.06 s (HMI 0.12 s) is reacted to, <= 0.03 s
# (HMI 0.06 s) tolerated: six and three cycles
REACT_CYCLES = 6
TOLERATE_CYCLES = 3

REACT, TOLERATE, BY_RULE = "react", "tolerate", "by rule"


@dataclass(frozen=True)
class Expectation:
    """``outcome``: react | tolerate | by rule; ``code``: the FaultCode name owed (react);
    ``latched``: the fault holds until a FaultAck (``fault_latch`` judges its release)."""

    outcome: str
    code: str | None = None
    latched: bool = False
    why: str = ""


def _cycle_s(icd: IcdMap, message: str) -> float | None:
    for m in icd.sensors:
        if m.name == message:
            return m.cycle_ms / 1000.0
    return None


def timeout_s(icd: IcdMap, message: str) -> float:
    """How long ``message`` may be missing before the controller must call it lost."""
    cycle = _cycle_s(icd, message)
    return TIMEOUT_CYCLES * (cycle if cycle is not None else icd.control_period_s)


def _timeout_code(icd: IcdMap, message: str) -> str | None:
    if message in {m.name for m in icd.messages(SUPERVISED)}:
        return "SENSOR_TIMEOUT"
    if icd.hmi is not None and message == icd.hmi.name:
        return "HMI_TIMEOUT"
    return None


def default_expectation(inj: FaultInjection | Mapping[str, Any], icd: IcdMap) -> Expectation:
    """The expectation of one injection (a :class:`FaultInjection` or its JSON form)."""
    def get(key: str) -> Any:
        return inj.get(key) if isinstance(inj, Mapping) else getattr(inj, key)

    kind, message, duration = str(get("kind")), str(get("message")), float(get("duration_s"))
    expect = get("expect")
    supervised = message in {m.name for m in icd.messages(SUPERVISED)}
    if kind == "delay":  # judged by the timeout rules on the frames' age
        duration = float(dict(get("params") or {})["delay_ms"]) / 1000.0
    if kind in ("drop", "delay"):
        code = _timeout_code(icd, message)
        cycle = _cycle_s(icd, message) or icd.control_period_s
        if code is None:
            natural = Expectation(TOLERATE, why=f"no ICD rule supervises {message}'s arrival")
        elif duration >= REACT_CYCLES * cycle - 1e-9:
            natural = Expectation(REACT, code, why=f"missing for more than "
                                  f"{TIMEOUT_CYCLES * cycle * 1e3:.0f} ms")
        elif duration <= TOLERATE_CYCLES * cycle + 1e-9:
            natural = Expectation(TOLERATE, why=f"a gap of at most {TOLERATE_CYCLES} cycles")
        else:
            natural = Expectation("", code, why=f"between {TOLERATE_CYCLES} and "
                                  f"{REACT_CYCLES} cycles of {message}: say expect")
    elif kind in E2E_KINDS:
        natural = (Expectation(REACT, "E2E_ERROR", why="an E2E error on a 10 ms sensor frame")
                   if supervised else
                   Expectation("", "E2E_ERROR", why=f"the ICD's E2E rule is written for the "
                               f"10 ms sensor frames, not {message}: say expect"))
    elif kind == "signal_invalid":
        natural = Expectation(REACT, "SIGNAL_INVALID", latched=True,
                              why="a reserved invalid value (ICD 1.1)")
    elif kind in RULE_KINDS:
        natural = Expectation(BY_RULE, why="the ICD 1.1 plausibility rules on the values sent")
    else:
        natural = Expectation(TOLERATE, why="no ICD rule: the commands keep their timing")
    if expect is None:
        return natural
    if expect == REACT:
        code = natural.code
        return Expectation(REACT, code, latched=code in LATCHED_CODES, why="expect = react")
    return Expectation(TOLERATE, why="expect = tolerate")


def check_expectations(injections: Sequence[FaultInjection], icd: IcdMap) -> None:
    """Refuse an injection whose expectation the rules leave open (naming its key)."""
    for inj in injections:
        e = default_expectation(inj, icd)
        if not e.outcome:
            raise InjectionError(f"{inj.where}.expect", f"{inj.label()}: {e.why} "
                                 "(react or tolerate)")
