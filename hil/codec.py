"""The bench's CAN codec: the DBC through cantools, plus E2E protection.

``Codec.load()`` loads a DBC (default ``dbc/ebike.dbc``) with cantools in strict
mode. Every message needs a ``GenMsgCycleTime``; its E2E protection
(:class:`hil.protection.Protection`) is the one a binding gives, or else the one its
DBC says (:func:`hil.protection.from_dbc`: the ICD's AUTOSAR profile 2 with
``<Msg>_CRC`` at 0|8, ``<Msg>_Counter`` at 8|4 and the ``E2EDataId`` attribute).
For a profile-2 message the Data ID is also copied into cantools' AUTOSAR E2E
properties (``msg.autosar.e2e``; the same Data ID for all 16 counter values), which
cantools' DBC parser cannot fill, so ``cantools.autosar.check_profile2_crc(data, msg)``
works on the loaded database too. Standard (11-bit) and extended (29-bit) IDs,
Intel and Motorola signals and frames of 1 to 8 bytes are supported (classical CAN).

``encode`` packs a message by name with its own TX alive counter and a fresh
CRC; ``decode`` never raises and reports every problem of a received frame as
:class:`FrameError` members. Signal values are physical (scaled) numbers; enum
signals are their raw integers (cantools ``decode_choices=False``).

A Codec is not thread-safe: give each sending or receiving loop its own, or
hold a lock.
"""

from __future__ import annotations

import enum
import hashlib
import logging
import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import can
import cantools
from cantools.database.can import Database

from hil.codecspec import Spec, make_spec
from hil.e2e import CounterCheck, RxCounters
from hil.errors import CodecError, DbcError
from hil.protection import Protection
from hil.resources import default_dbc_path

log = logging.getLogger(__name__)



class FrameError(enum.Enum):
    """What can be wrong with a received frame."""

    UNKNOWN_ID = "unknown_id"  # 11-bit ID not in the DBC
    WRONG_DLC = "wrong_dlc"  # DLC or payload length is not the DBC's
    BAD_CRC = "bad_crc"  # E2E CRC-8 does not match
    REPEATED_COUNTER = "repeated_counter"  # alive counter same as the previous frame of this ID
    SKIPPED_COUNTER = "skipped_counter"  # alive counter jumped by more than one
    OUT_OF_RANGE = "out_of_range"  # a signal outside its DBC [min|max]
    EXTENDED_ID = "extended_id"  # 29-bit frame whose ID the DBC does not have
    ERROR_FRAME = "error_frame"  # a CAN error frame
    REMOTE_FRAME = "remote_frame"  # an RTR frame: the ICD has none


@dataclass(frozen=True, slots=True)
class Decoded:
    """The result of decoding one received frame.

    ``message`` is the DBC message name when the ID is known (``None`` otherwise);
    ``signals`` the physical signal values when the payload could be unpacked
    (also for frames with a bad CRC or counter, for logging; ``ok`` tells whether
    to trust them); ``counter_skipped`` how many alive-counter values were missing
    before this frame.
    """

    arbitration_id: int
    message: str | None
    signals: dict[str, float] | None
    errors: tuple[FrameError, ...]
    counter_skipped: int = 0

    @property
    def ok(self) -> bool:
        return not self.errors


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()



class Codec:
    """Encode and decode the bench bus's frames (see the module docstring)."""

    def __init__(self, db: Database, path: Path, dbc_sha256: str,
                 protections: Mapping[str, Protection] | None = None) -> None:
        self.db = db
        self.path = path
        self.dbc_sha256 = dbc_sha256
        if not db.version:
            raise DbcError(f'{path}: no VERSION "x.y" line; the ICD versions the DBC')
        self.dbc_version: str = db.version
        if not db.messages:
            raise DbcError(f"{path}: the DBC defines no messages")
        given = dict(protections or {})
        specs = [make_spec(m, path, given.pop(m.name, None)) for m in db.messages]
        if given:
            raise DbcError(f"{path}: E2E protection given for message(s) not in the DBC: "
                           f"{', '.join(sorted(given))}")
        self._by_name: dict[str, Spec] = {s.name: s for s in specs}
        self._by_key: dict[tuple[int, bool], Spec] = {(s.frame_id, s.extended): s
                                                        for s in specs}
        self._tx_counter: dict[str, int] = {s.name: 0 for s in specs}
        self._rx = RxCounters()

    @classmethod
    def load(cls, path: str | Path | None = None,
             protections: Mapping[str, Protection] | None = None) -> Codec:
        """Load a DBC (default: :func:`default_dbc_path`) strictly; DbcError if it is unusable.

        ``protections`` (message name -> :class:`Protection`, from a binding) replace what
        the DBC says for those messages.
        """
        dbc_path = Path(path) if path is not None else default_dbc_path()
        if not dbc_path.is_file():
            hint = (" (the bench finds its DBC next to the hil package: install the project "
                    "editable with `pip install -e .`)" if path is None else "")
            raise DbcError(f"DBC file not found: {dbc_path}{hint}")
        try:
            db = cantools.database.load_file(dbc_path, database_format="dbc", strict=True)
        # cantools raises many types on a malformed file (ParseError, Error, KeyError,
        # ValueError, UnicodeDecodeError...): all mean the same to the user
        except Exception as exc:
            raise DbcError(f"{dbc_path}: not a valid DBC: {exc}") from exc
        if not isinstance(db, Database):
            raise DbcError(f"{dbc_path}: not a CAN database")
        return cls(db, dbc_path, _sha256(dbc_path), protections)

    # --- look-ups ---------------------------------------------------------------------

    def _spec(self, name: str) -> Spec:
        spec = self._by_name.get(name)
        if spec is None:
            raise CodecError(f"unknown message {name!r}; the DBC has: "
                             f"{', '.join(sorted(self._by_name))}")
        return spec

    def knows(self, name: str) -> bool:
        """Whether the DBC has a message ``name``."""
        return name in self._by_name

    @property
    def message_names(self) -> tuple[str, ...]:
        """Every message of the DBC, in DBC order."""
        return tuple(self._by_name)

    def names_sent_by(self, node: str) -> tuple[str, ...]:
        """The messages whose DBC sender is ``node`` (e.g. ``"BENCH"``), in DBC order."""
        return tuple(s.name for s in self._by_name.values() if node in s.message.senders)

    def frame_id(self, name: str) -> int:
        return self._spec(name).frame_id

    def is_extended(self, name: str) -> bool:
        """Whether the message has a 29-bit ID."""
        return self._spec(name).extended

    def cycle_time_ms(self, name: str) -> int:
        """The message's ``GenMsgCycleTime`` in ms."""
        return self._spec(name).cycle_time_ms

    def data_id(self, name: str) -> int:
        """The message's E2E Data ID (-1 when its protection has none)."""
        return self._spec(name).data_id

    def protection(self, name: str) -> Protection:
        """The message's E2E protection."""
        return self._spec(name).protection

    def counter_in(self, name: str, payload: bytes | bytearray) -> int | None:
        """The alive counter in a payload of message ``name`` (None: it has no counter)."""
        spec = self._spec(name)
        counter = spec.protection.counter_signal
        if counter is None:
            return None
        fast = spec.fast
        if fast is not None and fast.counter_shift >= 0:
            return (int.from_bytes(payload, "little") >> fast.counter_shift) & fast.counter_mask
        raw = spec.message.decode(bytes(payload), decode_choices=False, scaling=False)
        return int(raw[counter])  # type: ignore[call-overload,arg-type]

    # --- transmit ---------------------------------------------------------------------

    def encode(self, name: str, signals: Mapping[str, float], *, counter: int | None = None,
               crc_override: int | None = None) -> can.Message:
        """Pack message ``name`` with its E2E protection into a classical CAN frame.

        ``signals`` must hold every signal except the message's CRC and counter signals.
        The counter is the message's own TX alive counter (0 first, +1 per successful
        call, modulo the counter's range) unless ``counter`` is given (then the sequence
        is not advanced); ``crc_override`` replaces the computed CRC byte (fault injection).
        Raises CodecError on an unknown name, a missing, extra or non-finite signal, a
        value outside its DBC range, or a bad counter/CRC override.
        """
        spec = self._spec(name)
        prot = spec.protection
        fast = spec.fast
        if fast is not None and crc_override is None and counter is None:
            # the hot path: one loop checks and packs; anything odd falls through to the
            # checks below, which say what is wrong
            tx_counter = self._tx_counter[name]
            packed = fast.pack_checked(signals, tx_counter)
            if packed is not None:
                self._tx_counter[name] = (tx_counter + 1) % prot.counter_modulus
                if prot.crc_signal is not None:
                    packed[prot.crc_byte] = prot.crc(packed)
                return can.Message(arbitration_id=spec.frame_id, is_extended_id=spec.extended,
                                   dlc=spec.length, data=packed, check=False)
        data: dict[str, float] = {}
        for rng in spec.payload_ranges:
            try:
                value = signals[rng.name]
            except KeyError:
                missing = [r.name for r in spec.payload_ranges if r.name not in signals]
                raise CodecError(f"{name}: missing signal(s) {', '.join(missing)}") from None
            if not isinstance(value, numbers.Real) or not math.isfinite(value):
                raise CodecError(f"{name}: signal {rng.name} = {value!r} is not a finite number")
            if value < rng.minimum - rng.tolerance or value > rng.maximum + rng.tolerance:
                raise CodecError(f"{name}: signal {rng.name} = {value} outside its range "
                                 f"[{rng.minimum}, {rng.maximum}]")
            data[rng.name] = value
        if len(signals) != len(data):
            extra = sorted(set(signals) - set(data))
            filled = [s for s in (prot.counter_signal, prot.crc_signal) if s]
            raise CodecError(f"{name}: unknown signal(s) {', '.join(extra)}"
                             + (f" (the codec fills {' and '.join(filled)} itself)"
                                if filled else ""))
        if crc_override is not None and (prot.crc_signal is None
                                         or not isinstance(crc_override, int)
                                         or not 0 <= crc_override <= 0xFF):
            raise CodecError(f"{name}: crc_override {crc_override!r} is not one byte"
                             if prot.crc_signal else f"{name} has no CRC to override")
        if prot.counter_signal is not None:
            modulus = prot.counter_modulus
            if counter is None:  # advance only once everything has been checked
                tx_counter = self._tx_counter[name]
                self._tx_counter[name] = (tx_counter + 1) % modulus
            else:
                if not isinstance(counter, int) or not 0 <= counter < modulus:
                    raise CodecError(f"{name}: counter {counter!r} is not in 0..{modulus - 1}")
                tx_counter = counter
            data[prot.counter_signal] = tx_counter
        if prot.crc_signal is not None:
            data[prot.crc_signal] = 0
        payload = spec.fast.pack(data) if spec.fast is not None else bytearray(
            spec.message.encode(data, scaling=True, padding=False, strict=False))
        if prot.crc_signal is not None:
            payload[prot.crc_byte] = prot.crc(payload) if crc_override is None else crc_override
        return can.Message(arbitration_id=spec.frame_id, is_extended_id=spec.extended,
                           dlc=spec.length, data=payload, check=False)

    def skip_tx_counter(self, name: str, n: int) -> None:
        """Advance message ``name``'s TX alive counter by ``n`` without sending (a
        ``counter_skip`` fault: the next frame's counter jumps)."""
        modulus = self._spec(name).protection.counter_modulus
        self._tx_counter[name] = (self._tx_counter[name] + n) % modulus

    def with_raw(self, name: str, payload: bytes | bytearray, signal: str, raw: int
                 ) -> bytearray:
        """``payload`` with ``signal``'s raw value replaced by ``raw`` and its CRC (if
        any) recomputed: a value the encoder refuses (an ICD 1.1 invalid value), sent
        with valid E2E."""
        spec = self._spec(name)
        decoded = spec.message.decode(bytes(payload), decode_choices=False, scaling=False)
        values: dict[str, int | float] = {
            str(k): v for k, v in decoded.items()}  # type: ignore[union-attr,misc]
        values[signal] = raw
        out = bytearray(spec.message.encode(values, scaling=False, strict=False))
        prot = spec.protection
        if prot.crc_signal is not None:
            out[prot.crc_byte] = prot.crc(out)
        return out

    def reset_tx(self) -> None:
        """Restart every TX alive counter at 0."""
        for name in self._tx_counter:
            self._tx_counter[name] = 0

    # --- receive ----------------------------------------------------------------------

    def decode(self, msg: can.Message) -> Decoded:
        """Decode a received frame; never raises, whatever the frame."""
        try:
            return self._decode(msg)
        # the receive path must survive anything the bus delivers: count, log, carry on
        except Exception:
            log.exception("unexpected failure decoding a frame: %r", msg)
            arbitration_id = getattr(msg, "arbitration_id", -1)
            extended = bool(getattr(msg, "is_extended_id", False))
            spec = self._by_key.get((arbitration_id, extended)) \
                if isinstance(arbitration_id, int) else None
            return Decoded(arbitration_id if isinstance(arbitration_id, int) else -1,
                           spec.name if spec else None, None,
                           (FrameError.WRONG_DLC if spec else FrameError.UNKNOWN_ID,))

    def _decode(self, msg: can.Message) -> Decoded:
        arbitration_id = msg.arbitration_id
        if msg.is_error_frame:
            return Decoded(arbitration_id, None, None, (FrameError.ERROR_FRAME,))
        spec = self._by_key.get((arbitration_id, bool(msg.is_extended_id)))
        if spec is None:
            return Decoded(arbitration_id, None, None, (
                FrameError.EXTENDED_ID if msg.is_extended_id else FrameError.UNKNOWN_ID,))
        name = spec.name
        if msg.is_remote_frame:
            return Decoded(arbitration_id, name, None, (FrameError.REMOTE_FRAME,))
        data = msg.data
        length = spec.length
        if msg.dlc != length or data is None or len(data) != length:
            return Decoded(arbitration_id, name, None, (FrameError.WRONG_DLC,))
        payload = bytes(data)
        signals: dict[str, float] = spec.fast.unpack(payload) if spec.fast is not None \
            else spec.message.decode(payload, decode_choices=False,
                                     scaling=True)  # type: ignore[assignment]
        errors: list[FrameError] = []
        skipped = 0
        prot = spec.protection
        if prot.crc_signal is not None and payload[prot.crc_byte] != prot.crc(payload):
            errors.append(FrameError.BAD_CRC)
        elif prot.counter_signal is not None:
            outcome, skipped = self._rx.check(arbitration_id, int(signals[prot.counter_signal]),
                                              prot.counter_modulus)
            if outcome is CounterCheck.REPEATED:
                errors.append(FrameError.REPEATED_COUNTER)
            elif outcome is CounterCheck.SKIPPED:
                errors.append(FrameError.SKIPPED_COUNTER)
        for rng in spec.payload_ranges:
            value = signals[rng.name]
            if value < rng.minimum - rng.tolerance or value > rng.maximum + rng.tolerance:
                errors.append(FrameError.OUT_OF_RANGE)
                break
        return Decoded(arbitration_id, name, signals, tuple(errors), skipped)

    def reset_rx(self) -> None:
        """Forget the receive alive-counter state: the next frame of every ID is accepted."""
        self._rx.reset()
