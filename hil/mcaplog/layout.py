"""The MCAP layout of a run: topics, schemas, and the JSON form of each record.

One place defines how a run maps onto MCAP, so the writer, the reader and the
recovery tool agree (``docs/mcap.md`` describes the same layout for humans):

- ``/can/rx``, ``/can/tx``: every raw frame as ROS 2 ``can_msgs/msg/Frame``
  (CDR, written through ``mcap-ros2-support``; ``header.stamp`` is the
  frame's ``wall_time_ns``, the bench's monotonic clock).
- ``/frames/<dir>/<Message>``: the decoded frame, ``FrameRecord.to_json()``
  (JSON); frames of IDs not in the DBC on ``/frames/<dir>/unknown``.
- ``/plant/state``: ``PeriodRecord`` without its timing fields (100 Hz).
- ``/bench/timing``: the period's ``tick_lateness_ns``, ``tick_overruns``,
  ``transport_drops``, ``peer_drops``, ``frame_lateness_ns``, ``commands_late``,
  ``drift_ns`` and ``controller_wait_ns`` (plus ``tick_lateness_max_us`` for
  plotting); the reader merges it back.
- ``/gates/status``, ``/gates/events``, ``/log`` (``foxglove.Log``),
  ``/bench/run_info``, ``/bench/run_end``, ``/bench/summary``.
- ``/bench/limits``: the run's gate limits as plottable lines (cutoff speed,
  current cap, derating band, ...; :mod:`hil.mcaplog.limits`), one message
  per simulated second, so a plot can draw them beside the signals.

JSON has no NaN or infinity, and Foxglove rejects a message that contains
them, so non-finite floats are written as the strings ``"NaN"``,
``"Infinity"`` and ``"-Infinity"`` and turned back into floats on reading
(only in float-typed record fields; anywhere in the free-form gate-event
``detail`` and the summary).

Times: ``log_time`` is the record's sim time in ns (clamped to be
non-negative and non-decreasing within a file, the exact value stays in the
JSON); ``publish_time`` is the bench's ``time.monotonic_ns()`` (a frame's
``wall_time_ns``). The ``/bench/run_info`` channel's metadata holds the
layout version and the offset that turns monotonic ns into Unix ns.
"""

from __future__ import annotations

import json
import math
from typing import Any, Final

import orjson

from hil.records import FrameRecord, PeriodRecord

LAYOUT_VERSION: Final = "1"
PROFILE: Final = ""  # mixed CDR and JSON channels: no single well-known profile applies

TOPIC_CAN: Final = {"rx": "/can/rx", "tx": "/can/tx"}
FRAMES_PREFIX: Final = "/frames/"
UNKNOWN_MESSAGE: Final = "unknown"
TOPIC_PLANT_STATE: Final = "/plant/state"
TOPIC_TIMING: Final = "/bench/timing"
TOPIC_GATE_STATUS: Final = "/gates/status"
TOPIC_GATE_EVENTS: Final = "/gates/events"
TOPIC_LOG: Final = "/log"
TOPIC_RUN_INFO: Final = "/bench/run_info"
TOPIC_RUN_END: Final = "/bench/run_end"
TOPIC_SUMMARY: Final = "/bench/summary"
TOPIC_LIMITS: Final = "/bench/limits"
TOPIC_FAULTS: Final = "/bench/faults"
TOPIC_TIMELINE: Final = "/bench/timeline"

TIMING_FIELDS: Final = ("tick_lateness_ns", "tick_overruns", "transport_drops", "peer_drops",
                        "frame_lateness_ns", "commands_late", "drift_ns", "controller_wait_ns")

# ROS 2 concatenated message definition of can_msgs/msg/Frame (ros2/ros_canopen, rolling),
# with its dependencies in the format `ros2 bag record` stores in MCAP schemas.
CAN_FRAME_SCHEMA_NAME: Final = "can_msgs/msg/Frame"
CAN_FRAME_MSGDEF: Final = """std_msgs/Header header
uint32 id
bool is_rtr
bool is_extended
bool is_error
uint8 dlc
uint8[8] data

================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
"""
CAN_FRAME_DATA_BYTES: Final = 8  # classic CAN; longer payloads stay whole in /frames/*

_NUMBER_OR_TOKEN: Final = {"type": ["number", "string", "null"]}

JSON_SCHEMAS: Final[dict[str, dict[str, Any]]] = {
    "hil.FrameRecord": {
        "title": "hil.FrameRecord",
        "description": "One CAN frame with its decode result (FrameRecord.to_json()).",
        "type": "object",
        "properties": {
            "seq": {"type": "integer"},
            "sim_time_s": _NUMBER_OR_TOKEN,
            "wall_time_ns": {"type": "integer"},
            "direction": {"type": "string", "enum": ["rx", "tx"]},
            "arbitration_id": {"type": "integer"},
            "is_extended_id": {"type": "boolean"},
            "is_error_frame": {"type": "boolean"},
            "is_remote_frame": {"type": "boolean"},
            "dlc": {"type": "integer"},
            "data": {"type": "string", "description": "payload as hex"},
            "message": {"type": ["string", "null"]},
            "signals": {"type": ["object", "null"], "additionalProperties": _NUMBER_OR_TOKEN},
            "errors": {"type": "array", "items": {"type": "string"}},
            "counter_skipped": {"type": "integer"},
        },
    },
    "hil.PlantState": {
        "title": "hil.PlantState",
        "description": "PeriodRecord.to_json() without the tick timing fields (see /bench/timing).",
        "type": "object",
        "properties": {
            "seq": {"type": "integer"},
            "sim_time_s": _NUMBER_OR_TOKEN,
            "speed_kmh": _NUMBER_OR_TOKEN,
            "motor_torque_nm": _NUMBER_OR_TOKEN,
            "iq_a": _NUMBER_OR_TOKEN,
            "case_temp_k": _NUMBER_OR_TOKEN,
            "winding_temp_k": _NUMBER_OR_TOKEN,
            "soc_pct": _NUMBER_OR_TOKEN,
            "safe_state": {"type": "boolean"},
            "energy_j": {"type": "object", "additionalProperties": _NUMBER_OR_TOKEN},
        },
        "additionalProperties": True,
    },
    "hil.TickTiming": {
        "title": "hil.TickTiming",
        "description": "Bench timing of one control period: ticks, frames, commands, drops.",
        "type": "object",
        "properties": {
            "seq": {"type": "integer"},
            "sim_time_s": _NUMBER_OR_TOKEN,
            "tick_lateness_ns": {"type": "array", "items": {"type": "integer"}},
            "tick_overruns": {"type": "integer"},
            "transport_drops": {"type": "integer"},
            "peer_drops": {"type": "integer"},
            "frame_lateness_ns": {"type": "array", "items": {"type": "integer"}},
            "commands_late": {"type": "integer"},
            "drift_ns": {"type": "integer"},
            "controller_wait_ns": {"type": "integer"},
            "tick_lateness_max_us": {"type": ["number", "null"]},
        },
    },
    "hil.GateStatus": {
        "title": "hil.GateStatus",
        "type": "object",
        "properties": {
            "seq": {"type": "integer"},
            "sim_time_s": _NUMBER_OR_TOKEN,
            "statuses": {"type": "object", "additionalProperties": {"type": "string"}},
        },
    },
    "hil.GateEvent": {
        "title": "hil.GateEvent",
        "type": "object",
        "properties": {
            "seq": {"type": "integer"},
            "sim_time_s": _NUMBER_OR_TOKEN,
            "gate": {"type": "string"},
            "verdict": {"type": "string"},
            "detail": {"type": "object"},
        },
    },
    "hil.TimelineEvent": {
        "title": "hil.TimelineEvent",
        "description": "an event of the rider's timeline as applied (legal.md, [[event]])",
        "type": "object",
        "properties": {
            "seq": {"type": "integer"},
            "sim_time_s": _NUMBER_OR_TOKEN,
            "kind": {"type": "string"},
            "position_m": _NUMBER_OR_TOKEN,
            "detail": {"type": "object"},
        },
    },
    "hil.FaultEvent": {
        "title": "hil.FaultEvent",
        "description": "the start or end of a fault injection (faults.md)",
        "type": "object",
        "properties": {
            "sim_time_s": _NUMBER_OR_TOKEN,
            "event": {"type": "string", "enum": ["start", "end"]},
            "injection": {"type": "object"},
        },
    },
    # foxglove.Log as JSON schema (https://docs.foxglove.dev/docs/visualization/message-schemas/log)
    "foxglove.Log": {
        "title": "foxglove.Log",
        "description": "A log message",
        "type": "object",
        "properties": {
            "timestamp": {
                "type": "object",
                "properties": {"sec": {"type": "integer", "minimum": 0},
                               "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}},
            },
            "level": {"type": "integer",
                      "description": "0 UNKNOWN, 1 DEBUG, 2 INFO, 3 WARNING, 4 ERROR, 5 FATAL"},
            "message": {"type": "string"},
            "name": {"type": "string"},
            "file": {"type": "string"},
            "line": {"type": "integer", "minimum": 0},
        },
    },
    "hil.Limits": {
        "title": "hil.Limits",
        "description": "The run's gate limits, for drawing beside the signals (1 Hz).",
        "type": "object",
        "properties": {"seq": {"type": "integer"}, "sim_time_s": _NUMBER_OR_TOKEN},
        "additionalProperties": _NUMBER_OR_TOKEN,
    },
    "hil.RunInfo": {"title": "hil.RunInfo", "type": "object"},
    "hil.RunEnd": {"title": "hil.RunEnd", "type": "object"},
    "hil.Summary": {"title": "hil.Summary", "description": "summary.json of the run",
                    "type": "object"},
}

TOPIC_SCHEMAS: Final = {
    TOPIC_PLANT_STATE: "hil.PlantState",
    TOPIC_TIMING: "hil.TickTiming",
    TOPIC_GATE_STATUS: "hil.GateStatus",
    TOPIC_GATE_EVENTS: "hil.GateEvent",
    TOPIC_FAULTS: "hil.FaultEvent",
    TOPIC_TIMELINE: "hil.TimelineEvent",
    TOPIC_LOG: "foxglove.Log",
    TOPIC_RUN_INFO: "hil.RunInfo",
    TOPIC_RUN_END: "hil.RunEnd",
    TOPIC_SUMMARY: "hil.Summary",
    TOPIC_LIMITS: "hil.Limits",
}


def frames_topic(direction: str, message: str | None) -> str:
    """The decoded-frame topic of one direction and DBC message name."""
    return f"{FRAMES_PREFIX}{direction}/{message if message is not None else UNKNOWN_MESSAGE}"


# --- Python logging levels <-> foxglove.Log levels --------------------------------------------

def foxglove_level(py_level: int) -> int:
    """Map a :mod:`logging` level to a ``foxglove.Log`` level (1 DEBUG .. 5 FATAL)."""
    if py_level >= 50:
        return 5
    if py_level >= 40:
        return 4
    if py_level >= 30:
        return 3
    if py_level >= 20:
        return 2
    if py_level >= 1:
        return 1
    return 0


# --- non-finite floats ------------------------------------------------------------------------

_TO_TOKEN: Final = {math.inf: "Infinity", -math.inf: "-Infinity"}
_FROM_TOKEN: Final = {"NaN": math.nan, "Infinity": math.inf, "-Infinity": -math.inf}


def _plain(obj: Any) -> Any:
    """``json.dumps`` default: NumPy / JAX scalars become Python numbers."""
    item = getattr(obj, "item", None)
    if callable(item) and getattr(obj, "ndim", 1) == 0:
        return item()
    raise TypeError(f"{type(obj).__name__} is not JSON serializable")


def _tokenize(obj: Any) -> Any:
    if not isinstance(obj, str | int | float | dict | list | tuple) and obj is not None:
        try:
            obj = _plain(obj)
        except TypeError:
            return obj
    if isinstance(obj, float):
        if math.isnan(obj):
            return "NaN"
        return _TO_TOKEN.get(obj, obj)
    if isinstance(obj, dict):
        return {k: _tokenize(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_tokenize(v) for v in obj]
    return obj


def untokenize(obj: Any) -> Any:
    """Turn the non-finite tokens back into floats anywhere inside ``obj``."""
    if isinstance(obj, str):
        return _FROM_TOKEN.get(obj, obj)
    if isinstance(obj, dict):
        return {k: untokenize(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [untokenize(v) for v in obj]
    return obj


def untokenize_fields(d: dict[str, Any], keep: frozenset[str]) -> dict[str, Any]:
    """Untokenize every field of ``d`` except the string-typed ones named in ``keep``."""
    return {k: (v if k in keep else untokenize(v)) for k, v in d.items()}


_ENCODER: Final = json.JSONEncoder(separators=(",", ":"), allow_nan=False, default=_plain)


def _nones(obj: Any) -> int:
    """How many ``None`` values ``obj`` holds, at any depth."""
    if obj is None:
        return 1
    if isinstance(obj, dict):
        return sum(_nones(v) for v in obj.values())
    if isinstance(obj, list | tuple):
        return sum(_nones(v) for v in obj)
    return 0


def dumps(obj: Any) -> bytes:
    """Compact, strict JSON (non-finite floats become tokens).

    orjson encodes it first (a frame record in 1 to 2 us, a period record in 4, against
    8 to 10 and 30 with the standard library's encoder, measured here): orjson writes
    every NaN and infinity as ``null``, so its text is kept only when it holds exactly
    as many ``null`` as ``obj`` holds ``None`` (no non-finite float, and no ``"null"``
    inside a string either); anything else, and whatever orjson refuses (keys that are
    not strings, integers beyond 64 bits), goes through the standard library's encoder
    and the tokens. The two encoders write the same values (a float as its shortest
    repr; orjson spells ``2.8e-05`` as ``0.000028``): ``loads`` reads the same record back.
    """
    try:
        fast = orjson.dumps(obj, default=_plain)
    except TypeError:  # orjson.JSONEncodeError is one
        pass
    else:
        nulls = fast.count(b"null")
        if nulls == 0 or nulls == _nones(obj):
            return fast
    try:
        text = _ENCODER.encode(obj)
    except ValueError:
        text = _ENCODER.encode(_tokenize(obj))
    return text.encode()


def has_tokens(data: bytes) -> bool:
    """Whether a JSON payload may hold a non-finite token (a cheap substring test)."""
    return b'"NaN"' in data or b'Infinity"' in data


_DECODER: Final = json.JSONDecoder()


def loads(data: bytes) -> Any:
    """A record's JSON: orjson (the same values, in a third of the time), or the standard
    library's decoder for what orjson refuses (a bare ``NaN``, an integer beyond 64 bits)."""
    try:
        return orjson.loads(data)
    except orjson.JSONDecodeError:
        return _DECODER.decode(data.decode())


def schema_bytes(name: str) -> bytes:
    return json.dumps(JSON_SCHEMAS[name], separators=(",", ":")).encode()


# --- fast record -> JSON dicts (equal to the records' own to_json(), which uses the slow
# dataclasses.asdict: 26 us a frame, 50 us a period here; these take 2-4 us) ---------------

def frame_json(rec: FrameRecord) -> dict[str, Any]:
    """``rec.to_json()``, built directly (tests check it equals ``to_json()``)."""
    return {"seq": rec.seq, "sim_time_s": rec.sim_time_s, "wall_time_ns": rec.wall_time_ns,
            "direction": rec.direction, "arbitration_id": rec.arbitration_id,
            "is_extended_id": rec.is_extended_id, "is_error_frame": rec.is_error_frame,
            "is_remote_frame": rec.is_remote_frame, "dlc": rec.dlc, "data": rec.data.hex(),
            "message": rec.message,
            "signals": None if rec.signals is None else dict(rec.signals),
            "errors": list(rec.errors), "counter_skipped": rec.counter_skipped}


_PERIOD_FIELDS: Final = tuple(PeriodRecord.__dataclass_fields__)
_CROSS_FIELDS: Final = frozenset({"cross_up_time_s", "cross_up_speed_kmh", "cross_down_time_s",
                                  "cross_down_speed_kmh"})
_PERIOD_SEQUENCES: Final = frozenset({"suppressed", "tick_lateness_ns", "frame_lateness_ns"})


def period_json(rec: PeriodRecord) -> dict[str, Any]:
    """``rec.to_json()``, built directly (tests check it equals ``to_json()``)."""
    d: dict[str, Any] = {}
    for name in _PERIOD_FIELDS:
        value = getattr(rec, name)
        if name in _CROSS_FIELDS:
            d[name] = None if math.isnan(value) else value
        elif name in _PERIOD_SEQUENCES:
            d[name] = list(value)
        elif name == "energy_j":
            d[name] = dict(value)
        else:
            d[name] = value
    return d
