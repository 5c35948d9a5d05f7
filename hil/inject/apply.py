"""The bench's frames as an injection disturbs them (``faults.md``), and nothing more.

:class:`Injector` is asked, for every bench frame about to be encoded, what to
send instead (:meth:`Injector.frames`): nothing (``drop``), the frame with a
signal forced, frozen, offset, scaled, noisy or invalid (E2E valid: the CRC is
computed over the disturbed payload), with a wrong CRC, a frozen, repeated or
skipping alive counter, a wrong length, or twice. Outside an injection the
frame is the codec's own, and the counters and CRCs stay consistent across
one: a frozen counter runs on underneath (the frame after the freeze carries
the next counter as if nothing happened), a dropped frame consumes none. An
injection starts at its sim time (``at_s``) or at the first period whose plant
has travelled ``at_m``; :meth:`Injector.update` is told each period's time
and position and reports each start and end (``on_event``: ``/bench/faults``).
"""

from __future__ import annotations

import itertools
import logging
import math
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

import can
import numpy as np

from hil.codec import Codec
from hil.dbcattrs import signal_bounds
from hil.inject.kinds import disturbed
from hil.inject.spec import BUS, FaultInjection, InjectionError
from hil.trigger import start_s

if TYPE_CHECKING:
    from hil.recorder import Recorder

FrameOut = tuple[dict[str, float], can.Message]
EventSink = Callable[[float, str, dict[str, Any]], None]
CRC_FLIP = 0xFF  # what a `crc` injection XORs into the CRC byte
FLOOD_NAME = "FLOOD"  # the message name a flood's frames are recorded under (not in the DBC)


@dataclass
class _State:
    inj: FaultInjection
    start_s: float | None = None  # resolved (at_m: once the plant got there)
    ended: bool = False
    frames: int = 0  # frames disturbed so far
    frozen_value: float | None = None
    frozen_counter: int | None = None
    rng: np.random.Generator | None = None
    queue: deque[tuple[float, dict[str, float], can.Message]] = field(default_factory=deque)

    def active(self, t_s: float) -> bool:
        return (self.start_s is not None and not self.ended
                and self.start_s - 1e-9 <= t_s < self.start_s + self.inj.duration_s - 1e-9)


def injection_json(inj: FaultInjection) -> dict[str, Any]:
    d = asdict(inj)
    d["label"] = inj.label()
    return d


class Injector:
    """Applies ``injections`` to the frames of ``codec`` (see the module docstring)."""

    def __init__(self, injections: Sequence[FaultInjection], codec: Codec,
                 on_event: EventSink | None = None) -> None:
        self.codec = codec
        self.on_event = on_event
        self._states = [_State(inj) for inj in injections]
        self._by_message: dict[str, list[_State]] = {}
        for st in self._states:
            self._check(st.inj)
            if st.inj.kind == "signal_noise":
                st.rng = np.random.default_rng(int(st.inj.params["seed"]))
            self._by_message.setdefault(st.inj.message, []).append(st)
        for group in self._by_message.values():
            _no_overlap([st.inj for st in group])

    def _check(self, inj: FaultInjection) -> None:
        if inj.kind == "flood":
            ident = int(inj.params["id"])
            for m in self.codec.db.messages:
                if m.frame_id == ident and not m.is_extended_frame:
                    raise InjectionError(f"{inj.where}.id", f"0x{ident:03X} is {m.name}'s ID: a "
                                         "flood is foreign traffic (an ID the DBC does not have)")
            return
        prot = self.codec.protection(inj.message)
        if inj.kind == "crc" and prot.crc_signal is None:
            raise InjectionError(f"{inj.where}.kind", f"{inj.message} carries no CRC")
        if inj.kind.startswith("counter_") and prot.counter_signal is None:
            raise InjectionError(f"{inj.where}.kind", f"{inj.message} has no alive counter")
        if inj.kind == "counter_skip" and not inj.params["skip"] < prot.counter_modulus:
            raise InjectionError(f"{inj.where}.skip", f"{inj.message}'s counter counts to "
                                 f"{prot.counter_modulus - 1}: a jump of {inj.params['skip']} "
                                 "is not one")
        if inj.kind == "signal_invalid":
            raw, value = self._invalid_raw(inj)
            lo, hi = self._bounds(inj)
            if lo <= value <= hi:
                raise InjectionError(f"{inj.where}.signal", f"{inj.message}.{inj.signal} "
                                     f"reserves no invalid value: raw {raw} is {value:g}, "
                                     f"inside its range [{lo:g}, {hi:g}] (ICD 1.1 reserves "
                                     "one on the 8-bit-or-wider value signals)")
        if inj.kind == "dlc":
            length = self.codec.db.get_message_by_name(inj.message).length
            if inj.params["dlc"] == length:
                raise InjectionError(f"{inj.where}.dlc", f"{inj.message} is {length} bytes "
                                     "long already")
        if inj.signal is not None and inj.kind == "signal_value":
            lo, hi = self._bounds(inj)
            if not lo <= inj.params["value"] <= hi:
                raise InjectionError(f"{inj.where}.value", f"{inj.params['value']:g} is outside "
                                     f"{inj.message}.{inj.signal}'s range [{lo:g}, {hi:g}] "
                                     "(for the reserved invalid value: signal_invalid)")

    def _bounds(self, inj: FaultInjection) -> tuple[float, float]:
        assert inj.signal is not None
        sig = self.codec.db.get_message_by_name(inj.message).get_signal_by_name(inj.signal)
        return signal_bounds(sig)

    def disturbs(self, message: str) -> bool:
        return message in self._by_message

    def dropping(self, t_s: float) -> tuple[str, ...]:
        """The messages a ``drop`` or ``delay`` injection withholds at ``t_s`` (a delayed
        frame goes out in a later period)."""
        return tuple(st.inj.message for st in self._states
                     if st.inj.kind in ("drop", "delay") and st.active(t_s))

    def active(self, message: str, t_s: float) -> bool:
        """Whether an injection disturbs ``message``'s frame at ``t_s``."""
        return any(st.active(t_s) for st in self._by_message.get(message, ()))

    @property
    def injections(self) -> tuple[FaultInjection, ...]:
        return tuple(st.inj for st in self._states)

    # ---------------------------------------------------------------- timing
    @property
    def condition_outputs(self) -> tuple[str, ...]:
        """The plant outputs the injections' ``when`` conditions read."""
        return tuple(dict.fromkeys(st.inj.when.output for st in self._states
                                   if st.inj.when is not None))

    def update(self, t_s: float, position_m: float,
               outputs: Mapping[str, float] | None = None) -> None:
        """The period at sim time ``t_s`` with the plant at ``position_m`` (and its latest
        ``outputs``, for the ``when`` conditions): starts and ends."""
        for st in self._states:
            inj = st.inj
            if st.start_s is None:
                met = inj.when is not None and outputs is not None and inj.when.met(outputs)
                st.start_s = start_s(inj.at_s, inj.at_m, t_s, position_m, met)
                if st.start_s is not None:
                    self._event(st.start_s, "start", st)
            if (st.start_s is not None and not st.ended
                    and t_s >= st.start_s + inj.duration_s - 1e-9):
                st.ended = True
                self._event(st.start_s + inj.duration_s, "end", st)

    def finish(self, t_s: float) -> list[str]:
        """The run ended at ``t_s``: end what still runs; the labels of the injections that
        never started or disturbed no frame."""
        for st in self._states:
            if st.start_s is not None and not st.ended:
                st.ended = True
                self._event(t_s, "end", st)
            st.queue.clear()  # delayed frames due after the run: never sent
        return [st.inj.label() for st in self._states if st.start_s is None or st.frames == 0]

    def _event(self, t_s: float, event: str, st: _State) -> None:
        if self.on_event is not None:
            detail = injection_json(st.inj)
            detail["start_s"] = st.start_s
            detail["frames_disturbed"] = st.frames
            self.on_event(t_s, event, detail)

    # ---------------------------------------------------------------- frames
    def frames(self, message: str, signals: dict[str, float], t_s: float) -> list[FrameOut]:
        """What to send for one due frame of ``message`` at ``t_s`` (possibly nothing)."""
        states = self._by_message.get(message, ())
        active = [st for st in states if st.active(t_s)]
        backlog = [st for st in states if st.queue and st not in active]
        if not active:
            # a delay that ended: its backlog first, in counter order, then this frame
            out = [(s, m) for st in backlog for _, s, m in _drain(st.queue)]
            return [*out, (signals, self.codec.encode(message, signals))]
        signals = dict(signals)
        for st in active:
            if st.inj.kind == "drop":
                st.frames += 1
                return []
            if st.inj.kind == "delay":
                st.frames += 1
                st.queue.append((t_s + float(st.inj.params["delay_ms"]) / 1000.0, signals,
                                 self.codec.encode(message, signals)))
                return []
            if st.inj.signal is not None and st.inj.kind != "signal_invalid":
                signals[st.inj.signal] = self._signal(st, signals[st.inj.signal])
        for st in active:
            if st.inj.kind == "counter_skip":
                self.codec.skip_tx_counter(message, int(st.inj.params["skip"]) - 1)
        msg = self.codec.encode(message, signals)
        out_signals = signals
        copies = 1
        for st in active:
            st.frames += 1
            kind = st.inj.kind
            if kind == "signal_invalid":
                msg, out_signals = self._invalid(st, msg, out_signals)
            elif kind == "crc":
                if disturbed(kind, st.frames, st.inj.params):
                    data = bytearray(msg.data)
                    data[self.codec.protection(message).crc_byte] ^= CRC_FLIP
                    msg = _message(msg, data)
            elif kind == "counter_freeze":
                counter = self.codec.counter_in(message, msg.data)
                if st.frozen_counter is None:
                    st.frozen_counter = counter
                if disturbed(kind, st.frames, st.inj.params):
                    # the codec's own counter ran on (it advanced in encode above)
                    msg = self.codec.encode(message, signals, counter=st.frozen_counter)
            elif kind == "dlc":
                n = int(st.inj.params["dlc"])
                short = bytes(msg.data[:n]).ljust(n, b"\0")
                msg = can.Message(arbitration_id=msg.arbitration_id,
                                  is_extended_id=msg.is_extended_id, dlc=n, data=short,
                                  check=False)
            elif kind == "duplicate" or (kind == "counter_repeat" and st.frames == 1):
                copies = 2  # the copy is the disturbed frame (hil.inject.kinds counts it)
        return [(out_signals, msg)] * copies

    def delayed(self, t_s: float, period_s: float) -> list[tuple[str, dict[str, float],
                                                                  can.Message]]:
        """The delayed frames due in the period from ``t_s`` (they go out after its own)."""
        out = []
        for st in self._states:
            while st.queue and st.queue[0][0] < t_s + period_s - 1e-9:
                _, signals, msg = st.queue.popleft()
                out.append((st.inj.message, signals, msg))
        return out

    def flood(self, t_s: float, period_s: float) -> list[can.Message]:
        """The flood frames of the period from ``t_s``: as many as keep each flood's rate
        (``floor(fps x time since its start)`` by the period's end), each carrying its
        running number (8 bytes, little-endian)."""
        out = []
        for st in self._by_message.get(BUS, ()):
            if not st.active(t_s):
                continue
            assert st.start_s is not None
            fps, ident = float(st.inj.params["fps"]), int(st.inj.params["id"])
            span = min(t_s + period_s, st.start_s + st.inj.duration_s) - st.start_s
            due = math.floor(span * fps + 1e-6)
            while st.frames < due:
                out.append(can.Message(arbitration_id=ident, is_extended_id=False, dlc=8,
                                       data=st.frames.to_bytes(8, "little"), check=False))
                st.frames += 1
        return out

    def _signal(self, st: _State, value: float) -> float:
        kind, p = st.inj.kind, st.inj.params
        if kind == "signal_freeze":
            if st.frozen_value is None:
                st.frozen_value = value
            return st.frozen_value
        if kind == "signal_value":
            return float(p["value"])
        if kind == "signal_offset":
            value = value + float(p["value"])
        elif kind == "signal_gain":
            value = value * float(p["value"])
        elif kind == "signal_noise":
            assert st.rng is not None
            value = value + float(st.rng.normal(0.0, float(p["sigma"])))
        lo, hi = self._bounds(st.inj)  # a disturbed sensor saturates like a real one
        return lo if value < lo else hi if value > hi else value

    def _invalid_raw(self, inj: FaultInjection) -> tuple[int, float]:
        """The reserved invalid raw value of the signal (all ones, or the most negative)
        and what it reads as."""
        assert inj.signal is not None
        sig = self.codec.db.get_message_by_name(inj.message).get_signal_by_name(inj.signal)
        raw = -(1 << (sig.length - 1)) if sig.is_signed else (1 << sig.length) - 1
        return raw, raw * float(sig.scale) + float(sig.offset)

    def _invalid(self, st: _State, msg: can.Message, signals: Mapping[str, float]
                 ) -> tuple[can.Message, dict[str, float]]:
        name, signal = st.inj.message, st.inj.signal
        assert signal is not None
        raw, value = self._invalid_raw(st.inj)
        data = self.codec.with_raw(name, msg.data, signal, raw)
        out = dict(signals)
        out[signal] = value
        return _message(msg, data), out


def injector_for(faults: Sequence[FaultInjection], codec: Codec, recorder: Recorder
                 ) -> Injector | None:
    """The run's injector (None without faults): its starts and ends are numbered records
    (``/bench/faults``, fed to the gates) and ``/log`` lines."""
    if not faults:
        return None

    def on_event(t_s: float, event: str, detail: dict[str, Any]) -> None:
        recorder.fault(t_s, event, detail)
        recorder.log(t_s, logging.WARNING, "hil.inject", f"fault {event}: {detail['label']}")

    return Injector(faults, codec, on_event)


def _no_overlap(injections: Sequence[FaultInjection]) -> None:
    """One injection at a time on a message: two at once would undo or mask each other
    (a second CRC flip restores the CRC, a frozen counter re-encodes a forced value away)."""
    if len(injections) < 2:
        return
    by_distance = [i for i in injections if i.at_s is None]
    if by_distance:
        first = by_distance[0]
        key = "at_m" if first.at_m is not None else "when"
        raise InjectionError(f"{first.where}.{key}", f"{first.message} has "
                             f"{len(injections)} injections and this one starts at a "
                             f"{'distance' if key == 'at_m' else 'condition'}: they could "
                             "overlap; start them at times (at_s)")
    spans = sorted(injections, key=lambda i: i.at_s or 0.0)
    for a, b in itertools.pairwise(spans):
        assert a.at_s is not None and b.at_s is not None
        if b.at_s < a.at_s + a.duration_s - 1e-9:
            raise InjectionError(f"{b.where}.at_s", f"overlaps {a.label()} on the same "
                                 "message; one injection at a time per message")


def _drain(queue: deque[tuple[float, dict[str, float], can.Message]]
           ) -> list[tuple[float, dict[str, float], can.Message]]:
    out = list(queue)
    queue.clear()
    return out


def _message(like: can.Message, data: bytes | bytearray) -> can.Message:
    return can.Message(arbitration_id=like.arbitration_id, is_extended_id=like.is_extended_id,
                       dlc=len(data), data=data, check=False)


def check_injections(injections: Sequence[FaultInjection], codec: Codec, bench_node: str,
                     clock: str | None) -> None:
    """The injections against the run's DBC: bench messages, not the clock, real signals."""
    from hil.inject.spec import check_against

    bench: dict[str, list[str]] = {}
    for m in codec.db.messages:
        if bench_node in m.senders:
            prot = codec.protection(m.name)
            skip = {prot.crc_signal, prot.counter_signal}
            bench[m.name] = [s.name for s in m.signals if s.name not in skip]
    check_against(injections, bench, clock)

