"""What a fault injection is: a disturbance of one bench message, when and for how long.

``faults.md`` lists the disturbance kinds; :data:`KINDS` holds each one's
parameters (with their defaults) and whether it acts on a signal. An
injection comes from a scenario's ``[[fault]]`` table (:func:`from_table`) or
from ``hil run --fault SPEC`` (:func:`parse`), in the grammar

    MESSAGE[.SIGNAL]:KIND[=VALUE][,PARAM=VALUE...]@START+DURATION

where START is ``12s`` (sim time), ``150m`` (distance travelled) or a condition on one
plant output, ``speed_kmh>24`` (the first period whose plant output meets it; ``>``,
``>=``, ``<``, ``<=``; the outputs of :data:`CONDITION_OUTPUTS`), DURATION ``0.3s``, and
VALUE the kind's main parameter (``crc=5`` is every 5th frame, ``signal_offset=5`` adds
5). Examples::

    BENCH_Wheel:crc@12s+0.3s
    BENCH_Battery.PackTemp:signal_offset=5@0s+60s
    BENCH_Pedal:counter_skip=3@40m+0.5s
    BENCH_Wheel:drop@speed_kmh>24+0.2s
    BUS:flood=4000,id=0x001@10s+30s

A scenario's ``[[fault]]`` gives the start as ``at_s``, ``at_m`` or ``when =
"speed_kmh > 24"``.

What can be checked without the DBC is checked here (a :class:`ScenarioError`
or :class:`ConfigError` naming the key); the message and signal names against
the run's binding by :func:`check_against`.
"""

from __future__ import annotations

import math
import operator
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Any

from hil.errors import ConfigError
from hil.records import PeriodRecord

REQUIRED = object()  # a parameter without a default


class InjectionError(ConfigError):
    """A fault injection that cannot be run; ``key`` names where it was written."""

    def __init__(self, key: str, problem: str) -> None:
        self.key, self.problem = key, problem
        super().__init__(f"{key}: {problem}")


def _err(key: str, problem: str) -> InjectionError:
    return InjectionError(key, problem)


@dataclass(frozen=True)
class Kind:
    """One disturbance kind of ``faults.md``."""

    name: str
    help: str
    params: Mapping[str, tuple[type, Any]] = field(default_factory=dict)  # name -> (type, default)
    signal: bool = False  # acts on one signal (``MESSAGE.SIGNAL``)
    main: str | None = None  # the parameter ``KIND=VALUE`` sets

    def defaults(self) -> dict[str, Any]:
        return {k: d for k, (_, d) in self.params.items() if d is not REQUIRED}


KINDS: dict[str, Kind] = {k.name: k for k in (
    Kind("drop", "withhold the message"),
    Kind("crc", "wrong CRC on every frame, or every `every`-th", {"every": (int, 1)},
         main="every"),
    Kind("counter_freeze", "the alive counter stops"),
    Kind("counter_repeat", "one frame sent twice with the same counter (at the start)"),
    Kind("counter_skip", "the counter jumps by `skip` on every frame", {"skip": (int, 2)},
         main="skip"),
    Kind("dlc", "the frame is `dlc` bytes long", {"dlc": (int, 6)}, main="dlc"),
    Kind("duplicate", "every frame sent twice in a row, same counter"),
    Kind("signal_freeze", "the signal keeps its value from the start; E2E valid", signal=True),
    Kind("signal_value", "the signal forced to `value`; E2E valid",
         {"value": (float, REQUIRED)}, signal=True, main="value"),
    Kind("signal_offset", "the signal plus `value`; E2E valid",
         {"value": (float, REQUIRED)}, signal=True, main="value"),
    Kind("signal_gain", "the signal times `value`; E2E valid",
         {"value": (float, REQUIRED)}, signal=True, main="value"),
    Kind("signal_noise", "Gaussian noise of `sigma`, seeded; E2E valid",
         {"sigma": (float, REQUIRED), "seed": (int, 0)}, signal=True, main="sigma"),
    Kind("signal_invalid", "the signal's reserved invalid raw value (ICD 1.1); E2E valid",
         signal=True),
    Kind("delay", "each frame sent `delay_ms` late, after the frames of the period it goes "
         "out in", {"delay_ms": (float, REQUIRED)}, main="delay_ms"),
    Kind("flood", "foreign frames with `id` at `fps` on the bus (target BUS)",
         {"id": (int, 0x001), "fps": (float, 2000.0)}, main="fps"),
)}
BUS = "BUS"  # a flood's target: the bus, not a message
MAX_FLOOD_FPS = 20000.0  # above a 1 Mbit/s CAN bus's capacity for 8-byte frames (~8700)
EXPECTS = ("react", "tolerate")


# the plant outputs a ``when`` condition may name: the period record's quantities
CONDITION_OUTPUTS: tuple[str, ...] = tuple(
    f.name for f in fields(PeriodRecord)
    if f.type == "float" and f.name != "sim_time_s" and not f.name.startswith("cross_"))
OPERATORS: dict[str, Callable[[float, float], bool]] = {
    ">=": operator.ge, "<=": operator.le, ">": operator.gt, "<": operator.lt}
_CONDITION = re.compile(r"^\s*(?P<output>[a-z_][a-z0-9_]*)\s*(?P<op>>=|<=|>|<)\s*"
                        r"(?P<value>[-+]?[0-9.]+(?:[eE][-+]?[0-9]+)?)\s*$")


@dataclass(frozen=True)
class Condition:
    """``output op value``: a start condition on one plant output (faults.md's ``when``)."""

    output: str
    op: str
    value: float

    def met(self, outputs: Mapping[str, float]) -> bool:
        return OPERATORS[self.op](outputs[self.output], self.value)

    def __str__(self) -> str:
        return f"{self.output} {self.op} {self.value:g}"


def parse_condition(text: Any, where: str) -> Condition:
    """``"speed_kmh > 24"`` (an :class:`InjectionError` naming ``where`` otherwise)."""
    m = _CONDITION.match(text) if isinstance(text, str) else None
    if m is None:
        raise _err(where, f"expected OUTPUT OP NUMBER, e.g. 'speed_kmh > 24' (OP one of "
                          f"{', '.join(OPERATORS)}), got {text!r}")
    if m["output"] not in CONDITION_OUTPUTS:
        raise _err(where, f"{m['output']!r} is not a plant output; one of "
                          f"{', '.join(CONDITION_OUTPUTS)}")
    value = float(m["value"])
    if not math.isfinite(value):
        raise _err(where, f"the value must be finite, got {m['value']!r}")
    return Condition(m["output"], m["op"], value)


@dataclass(frozen=True)
class FaultInjection:
    """One disturbance: ``kind`` on ``message`` (``signal``) from a start, for a duration."""

    kind: str
    message: str
    duration_s: float
    signal: str | None = None
    params: dict[str, Any] = field(default_factory=dict)
    at_s: float | None = None  # sim time of the start, or
    at_m: float | None = None  # the distance travelled at the start
    expect: str | None = None  # "react" | "tolerate"; None: the kind's default rule
    where: str = ""  # where it was written: "fault[2]" or "--fault ..."
    when: Condition | None = None  # or the first period whose plant output meets this

    def label(self) -> str:
        start = (f"{self.at_s:g} s" if self.at_s is not None else
                 f"{self.at_m:g} m" if self.at_m is not None else f"{self.when}")
        if self.kind == "flood":
            return (f"flood of 0x{int(self.params['id']):03X} at {self.params['fps']:g} fps "
                    f"at {start} for {self.duration_s:g} s")
        what = f"{self.message}.{self.signal}" if self.signal else self.message
        return f"{self.kind} on {what} at {start} for {self.duration_s:g} s"


def _typed(value: Any, kind: type, where: str) -> Any:
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if isinstance(value, bool) or not isinstance(value, kind):
        raise _err(where, f"must be {kind.__name__}, got {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise _err(where, f"must be finite, got {value!r}")
    return value


def _params(kind: Kind, given: Mapping[str, Any], where: str) -> dict[str, Any]:
    out = kind.defaults()
    for name, value in given.items():
        if name not in kind.params:
            takes = ", ".join(kind.params) or "no parameter"
            raise _err(f"{where}.{name}", f"{kind.name} takes {takes}")
        out[name] = _typed(value, kind.params[name][0], f"{where}.{name}")
    for name, (_, default) in kind.params.items():
        if default is REQUIRED and name not in out:
            raise _err(f"{where}.{name}", f"{kind.name} needs it")
    every, dlc, skip = out.get("every"), out.get("dlc"), out.get("skip")
    if every is not None and every < 1:
        raise _err(f"{where}.every", f"must be at least 1, got {every}")
    if dlc is not None and not 0 <= dlc <= 8:
        raise _err(f"{where}.dlc", f"a classical CAN frame has 0..8 bytes, got {dlc}")
    if skip is not None and skip < 2:
        raise _err(f"{where}.skip", "a jump is at least 2 (1 is the normal step)")
    if out.get("sigma") is not None and out["sigma"] <= 0:
        raise _err(f"{where}.sigma", "must be above 0")
    if out.get("delay_ms") is not None and out["delay_ms"] <= 0:
        raise _err(f"{where}.delay_ms", f"must be above 0, got {out['delay_ms']:g}")
    if kind.name == "flood":
        if not 0 <= out["id"] <= 0x7FF:
            raise _err(f"{where}.id", f"an 11-bit CAN ID (0 to 0x7FF), got {out['id']:#x}")
        if not 0 < out["fps"] <= MAX_FLOOD_FPS:
            raise _err(f"{where}.fps", f"must be above 0 and at most {MAX_FLOOD_FPS:g}, got "
                                       f"{out['fps']:g}")
    return out


def _kind(name: Any, where: str) -> Kind:
    kind = KINDS.get(name) if isinstance(name, str) else None
    if kind is None:
        raise _err(where, f"unknown kind {name!r}; one of {', '.join(KINDS)}")
    return kind


def _make(kind: Kind, message: str, signal: str | None, params: Mapping[str, Any],
          at_s: float | None, at_m: float | None, duration_s: float, expect: str | None,
          where: str, when: Condition | None = None) -> FaultInjection:
    if (kind.name == "flood") != (message == BUS):
        raise _err(f"{where}.message", f"a flood is foreign traffic on the bus: its target is "
                   f"{BUS}" if kind.name == "flood" else f"{kind.name} acts on a bench message, "
                   f"not the {BUS}")
    if kind.signal and not signal:
        raise _err(f"{where}.signal", f"{kind.name} acts on a signal: name one")
    if not kind.signal and signal:
        raise _err(f"{where}.signal", f"{kind.name} acts on the whole frame, not a signal")
    if sum(x is not None for x in (at_s, at_m, when)) != 1:
        raise _err(where, "give the start as exactly one of at_s, at_m and when")
    if (at_s is not None and at_s < 0) or (at_m is not None and at_m < 0):
        raise _err(where, "the start must not be negative")
    if not duration_s > 0:
        raise _err(f"{where}.duration_s", f"must be above 0, got {duration_s}")
    if expect is not None and expect not in EXPECTS:
        raise _err(f"{where}.expect", f"one of {', '.join(EXPECTS)}, got {expect!r}")
    return FaultInjection(kind.name, message, duration_s, signal, _params(kind, params, where),
                          at_s, at_m, expect, where, when)


TABLE_KEYS = {"kind", "message", "signal", "at_s", "at_m", "when", "duration_s", "expect"}


def from_table(entry: Any, where: str) -> FaultInjection:
    """One scenario ``[[fault]]`` table (``where``: its key, ``fault[i]``)."""
    if not isinstance(entry, dict):
        raise _err(where, "must be a table")
    kind = _kind(entry.get("kind"), f"{where}.kind")
    message = entry.get("message", BUS if kind.name == "flood" else None)
    if not isinstance(message, str) or not message:
        raise _err(f"{where}.message", "a bench message of the DBC is required")
    signal = entry.get("signal")
    if signal is not None and not isinstance(signal, str):
        raise _err(f"{where}.signal", f"must be a signal name, got {signal!r}")
    if "duration_s" not in entry:
        raise _err(f"{where}.duration_s", "is required")
    times = {k: _typed(entry[k], float, f"{where}.{k}")
             for k in ("at_s", "at_m", "duration_s") if k in entry}
    params = {k: v for k, v in entry.items() if k not in TABLE_KEYS}
    when = parse_condition(entry["when"], f"{where}.when") if "when" in entry else None
    return _make(kind, message, signal, params, times.get("at_s"), times.get("at_m"),
                 times["duration_s"], entry.get("expect"), where, when)


_SPEC = re.compile(r"^(?P<target>[^:@]+):(?P<kind>[a-z_]+)(?:=(?P<main>[^,@]+))?"
                   r"(?P<extra>(?:,[a-z_]+=[^,@]+)*)@(?:(?P<start>[0-9.eE+-]+)(?P<unit>s|m)"
                   r"|(?P<when>[a-z_][a-z0-9_]*(?:>=|<=|>|<)-?[0-9.]+(?:[eE]-?[0-9]+)?))"
                   r"\+(?P<dur>[0-9.eE+-]+)s$")


def _number(text: str, kind: type, where: str) -> Any:
    try:
        return int(text, 0) if kind is int else float(text)
    except ValueError:
        raise _err(where, f"{text!r} is not a{'n integer' if kind is int else ' number'}"
                          ) from None


def parse(text: str) -> FaultInjection:
    """One ``hil run --fault`` SPEC (grammar in the module docstring)."""
    where = f"--fault {text!r}"
    m = _SPEC.match(text.strip())
    if m is None:
        raise _err(where, "expected MESSAGE[.SIGNAL]:KIND[=VALUE][,PARAM=VALUE...]"
                          "@STARTs|STARTm|OUTPUT>VALUE+DURATIONs, e.g. "
                          "BENCH_Wheel:crc@12s+0.3s or BENCH_Wheel:drop@speed_kmh>24+0.2s")
    kind = _kind(m["kind"], where)
    message, _, signal = m["target"].partition(".")
    params: dict[str, Any] = {}
    if m["main"] is not None:
        if kind.main is None:
            raise _err(where, f"{kind.name} takes no value")
        params[kind.main] = _number(m["main"], kind.params[kind.main][0], where)
    for pair in filter(None, m["extra"].split(",")):
        name, _, value = pair.partition("=")
        if name not in kind.params:
            raise _err(where, f"{kind.name} takes {', '.join(kind.params) or 'none'}"
                              f", not {name}")
        params[name] = _number(value, kind.params[name][0], where)
    if m["when"] is not None:
        return _make(kind, message, signal or None, params, None, None,
                     _number(m["dur"], float, where), None, where,
                     parse_condition(m["when"], where))
    start = _number(m["start"], float, where)
    return _make(kind, message, signal or None, params,
                 start if m["unit"] == "s" else None, start if m["unit"] == "m" else None,
                 _number(m["dur"], float, where), None, where)


def check_against(injections: Sequence[FaultInjection], bench_messages: Mapping[str, Sequence[str]],
                  clock: str | None) -> None:
    """Each injection's message is a bench message (not the clock) and its signal is there.

    ``bench_messages``: message name -> its payload signals (CRC and counter excluded).
    """
    for inj in injections:
        if inj.kind == "flood":
            continue  # on the bus (hil.inject.apply checks its ID against the DBC)
        if inj.message == clock:
            raise _err(f"{inj.where}.message", f"{clock} is the clock; disturbing it is "
                              "not a fault of the controller's inputs")
        signals = bench_messages.get(inj.message)
        if signals is None:
            raise _err(f"{inj.where}.message", f"{inj.message!r} is not a bench message "
                              f"(one of {', '.join(bench_messages)})")
        if inj.signal is not None and inj.signal not in signals:
            raise _err(f"{inj.where}.signal", f"{inj.message} has no signal "
                              f"{inj.signal!r} (it has {', '.join(signals)})")
