"""The bench's CAN codec: the DBC through cantools, plus E2E protection.

``Codec.load()`` loads ``dbc/ebike.dbc`` with cantools in strict mode and
checks the E2E conventions of the ICD (every message: 8 bytes, an 11-bit ID,
``<Msg>_CRC`` at 0|8 and ``<Msg>_Counter`` at 8|4, the message attributes
``GenMsgCycleTime`` and ``E2EDataId``). The Data ID is also copied into
cantools' AUTOSAR E2E properties of each message (``msg.autosar.e2e``;
profile 2, the same Data ID for all 16 counter values), which cantools' DBC
parser cannot fill, so ``cantools.autosar.check_profile2_crc(data, msg)``
works on the loaded database too.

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
from cantools.database.can import Message as DbcMessage
from cantools.database.can.formats.arxml.end_to_end_properties import AutosarEnd2EndProperties
from cantools.database.can.formats.arxml.message_specifics import AutosarMessageSpecifics

from hil.e2e import (
    COUNTER_MASK,
    PROTECTED_PAYLOAD_BYTES,
    CounterCheck,
    RxCounters,
    counter_of,
    profile2_crc,
)
from hil.errors import CodecError, DbcError
from hil.fastpack import FastMessage, compile_message
from hil.resources import default_dbc_path

log = logging.getLogger(__name__)

CYCLE_TIME_ATTRIBUTE = "GenMsgCycleTime"
DATA_ID_ATTRIBUTE = "E2EDataId"
MAX_STANDARD_ID = 0x7FF




class FrameError(enum.Enum):
    """What can be wrong with a received frame."""

    UNKNOWN_ID = "unknown_id"  # 11-bit ID not in the DBC
    WRONG_DLC = "wrong_dlc"  # DLC or payload length is not the DBC's 8
    BAD_CRC = "bad_crc"  # E2E CRC-8 does not match
    REPEATED_COUNTER = "repeated_counter"  # alive counter same as the previous frame of this ID
    SKIPPED_COUNTER = "skipped_counter"  # alive counter jumped by more than one
    OUT_OF_RANGE = "out_of_range"  # a signal outside its DBC [min|max]
    EXTENDED_ID = "extended_id"  # 29-bit frame: the ICD has none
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


@dataclass(frozen=True, slots=True)
class _SignalRange:
    name: str
    minimum: float
    maximum: float
    tolerance: float  # cantools' own encode tolerance: |scale| * 1e-6


@dataclass(frozen=True, slots=True)
class _Spec:
    """Everything the hot path needs about one message, looked up once."""

    message: DbcMessage
    name: str
    frame_id: int
    data_id: int
    cycle_time_ms: int
    crc_signal: str
    counter_signal: str
    payload_ranges: tuple[_SignalRange, ...]  # every signal except CRC and counter
    all_ranges: tuple[_SignalRange, ...]
    fast: FastMessage | None  # compiled packer (hil.fastpack), None: cantools packs it


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _signal_range(message: DbcMessage, signal_name: str) -> _SignalRange:
    signal = message.get_signal_by_name(signal_name)
    scale = float(signal.scale)
    offset = float(signal.offset)
    raw_lo = -(1 << (signal.length - 1)) if signal.is_signed else 0
    raw_hi = (1 << (signal.length - 1)) - 1 if signal.is_signed else (1 << signal.length) - 1
    phys = sorted((raw_lo * scale + offset, raw_hi * scale + offset))
    lo = float(signal.minimum) if signal.minimum is not None else phys[0]
    hi = float(signal.maximum) if signal.maximum is not None else phys[1]
    if lo < phys[0] - abs(scale) * 1e-6 or hi > phys[1] + abs(scale) * 1e-6:
        raise DbcError(f"message {message.name}: signal {signal_name} range [{lo}|{hi}] does "
                       f"not fit its {signal.length}-bit raw range [{phys[0]}|{phys[1]}]")
    return _SignalRange(signal_name, lo, hi, abs(scale) * 1e-6)


def _attribute_int(message: DbcMessage, attribute: str, path: Path) -> int:
    dbc = message.dbc
    attr = dbc.attributes.get(attribute) if dbc is not None else None
    if attr is None:
        raise DbcError(f"{path}: message {message.name} (0x{message.frame_id:03X}) has no "
                       f'BA_ "{attribute}" attribute')
    try:
        return int(attr.value)
    except (TypeError, ValueError) as exc:
        raise DbcError(f"{path}: message {message.name}: attribute {attribute} is "
                       f"{attr.value!r}, not an integer") from exc


def _check_e2e_signal(message: DbcMessage, name: str, start: int, length: int,
                      path: Path) -> None:
    try:
        signal = message.get_signal_by_name(name)
    except KeyError as exc:
        raise DbcError(f"{path}: message {message.name} has no E2E signal {name} "
                       f"({start}|{length}@1+)") from exc
    if (signal.start, signal.length, signal.byte_order, signal.is_signed,
            float(signal.scale), float(signal.offset)) != (
            start, length, "little_endian", False, 1.0, 0.0):
        raise DbcError(f"{path}: message {message.name}: E2E signal {name} must be "
                       f"{start}|{length}@1+ (1,0), found {signal.start}|{signal.length}")


def _make_spec(message: DbcMessage, path: Path) -> _Spec:
    if message.is_extended_frame or message.frame_id > MAX_STANDARD_ID:
        raise DbcError(f"{path}: message {message.name} has a 29-bit ID "
                       f"0x{message.frame_id:X}; the ICD is CAN 2.0A (11-bit)")
    if message.length != PROTECTED_PAYLOAD_BYTES or message.is_fd:
        raise DbcError(f"{path}: message {message.name} has {message.length} bytes; the ICD "
                       f"uses classical 8-byte frames")
    crc_signal = f"{message.name}_CRC"
    counter_signal = f"{message.name}_Counter"
    _check_e2e_signal(message, crc_signal, 0, 8, path)
    _check_e2e_signal(message, counter_signal, 8, 4, path)
    cycle_time_ms = _attribute_int(message, CYCLE_TIME_ATTRIBUTE, path)
    if cycle_time_ms <= 0:
        raise DbcError(f"{path}: message {message.name}: {CYCLE_TIME_ATTRIBUTE} is "
                       f"{cycle_time_ms} ms; every ICD message is cyclic")
    data_id = _attribute_int(message, DATA_ID_ATTRIBUTE, path)
    if not 0 <= data_id <= 0xFF:
        raise DbcError(f"{path}: message {message.name}: {DATA_ID_ATTRIBUTE} {data_id} is "
                       f"not one byte")
    # cantools' DBC parser has no AUTOSAR section: give it the E2E properties ourselves
    e2e = AutosarEnd2EndProperties()
    e2e.category = "Profile2"
    e2e.data_ids = [data_id] * 16
    e2e.payload_length = PROTECTED_PAYLOAD_BYTES
    specifics = message.autosar or AutosarMessageSpecifics()
    specifics.e2e = e2e
    message.autosar = specifics
    all_ranges = tuple(_signal_range(message, s.name) for s in message.signals)
    payload_ranges = tuple(r for r in all_ranges if r.name not in (crc_signal, counter_signal))
    return _Spec(message=message, name=message.name, frame_id=message.frame_id,
                 data_id=data_id, cycle_time_ms=cycle_time_ms, crc_signal=crc_signal,
                 counter_signal=counter_signal, payload_ranges=payload_ranges,
                 all_ranges=all_ranges, fast=compile_message(
                     message, counter_signal=counter_signal, crc_signal=crc_signal,
                     ranges={r.name: (r.minimum - r.tolerance, r.maximum + r.tolerance)
                             for r in payload_ranges}))


class Codec:
    """Encode and decode the bench bus's frames (see the module docstring)."""

    def __init__(self, db: Database, path: Path, dbc_sha256: str) -> None:
        self.db = db
        self.path = path
        self.dbc_sha256 = dbc_sha256
        if not db.version:
            raise DbcError(f'{path}: no VERSION "x.y" line; the ICD versions the DBC')
        self.dbc_version: str = db.version
        if not db.messages:
            raise DbcError(f"{path}: the DBC defines no messages")
        specs = [_make_spec(m, path) for m in db.messages]
        self._by_name: dict[str, _Spec] = {s.name: s for s in specs}
        self._by_id: dict[int, _Spec] = {s.frame_id: s for s in specs}
        self._tx_counter: dict[str, int] = {s.name: 0 for s in specs}
        self._rx = RxCounters()

    @classmethod
    def load(cls, path: str | Path | None = None) -> Codec:
        """Load a DBC (default: :func:`default_dbc_path`) strictly; DbcError if it is unusable."""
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
        return cls(db, dbc_path, _sha256(dbc_path))

    # --- look-ups ---------------------------------------------------------------------

    def _spec(self, name: str) -> _Spec:
        spec = self._by_name.get(name)
        if spec is None:
            raise CodecError(f"unknown message {name!r}; the DBC has: "
                             f"{', '.join(sorted(self._by_name))}")
        return spec

    @property
    def message_names(self) -> tuple[str, ...]:
        """Every message of the DBC, in DBC order."""
        return tuple(self._by_name)

    def names_sent_by(self, node: str) -> tuple[str, ...]:
        """The messages whose DBC sender is ``node`` (e.g. ``"BENCH"``), in DBC order."""
        return tuple(s.name for s in self._by_name.values() if node in s.message.senders)

    def frame_id(self, name: str) -> int:
        return self._spec(name).frame_id

    def cycle_time_ms(self, name: str) -> int:
        """The message's ``GenMsgCycleTime`` in ms."""
        return self._spec(name).cycle_time_ms

    def data_id(self, name: str) -> int:
        """The message's E2E Data ID (``E2EDataId`` attribute)."""
        return self._spec(name).data_id

    # --- transmit ---------------------------------------------------------------------

    def encode(self, name: str, signals: Mapping[str, float], *, counter: int | None = None,
               crc_override: int | None = None) -> can.Message:
        """Pack message ``name`` with E2E protection into a classical 11-bit, 8-byte frame.

        ``signals`` must hold every signal except ``<name>_CRC`` and ``<name>_Counter``.
        The counter is the message's own TX alive counter (0 first, +1 mod 16 per
        successful call) unless ``counter`` is given (then the sequence is not advanced);
        ``crc_override`` replaces the computed CRC byte (fault injection).
        Raises CodecError on an unknown name, a missing, extra or non-finite signal, a
        value outside its DBC range, or a bad counter/CRC override.
        """
        spec = self._spec(name)
        fast = spec.fast
        if fast is not None and crc_override is None and counter is None:
            # the hot path: one loop checks and packs; anything odd falls through to the
            # checks below, which say what is wrong
            tx_counter = self._tx_counter[name]
            packed = fast.pack_checked(signals, tx_counter)
            if packed is not None:
                self._tx_counter[name] = (tx_counter + 1) & COUNTER_MASK
                packed[0] = profile2_crc(packed, spec.data_id)
                return can.Message(arbitration_id=spec.frame_id, is_extended_id=False, dlc=8,
                                   data=packed, check=False)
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
            raise CodecError(f"{name}: unknown signal(s) {', '.join(extra)} (the codec fills "
                             f"{spec.counter_signal} and {spec.crc_signal} itself)")
        if crc_override is not None and (not isinstance(crc_override, int)
                                         or not 0 <= crc_override <= 0xFF):
            raise CodecError(f"{name}: crc_override {crc_override!r} is not one byte")
        if counter is None:  # advance only once everything has been checked
            tx_counter = self._tx_counter[name]
            self._tx_counter[name] = (tx_counter + 1) & COUNTER_MASK
        else:
            if not isinstance(counter, int) or not 0 <= counter <= COUNTER_MASK:
                raise CodecError(f"{name}: counter {counter!r} is not in 0..{COUNTER_MASK}")
            tx_counter = counter
        data[spec.counter_signal] = tx_counter
        data[spec.crc_signal] = 0
        payload = spec.fast.pack(data) if spec.fast is not None else bytearray(
            spec.message.encode(data, scaling=True, padding=False, strict=False))
        payload[0] = profile2_crc(payload, spec.data_id) if crc_override is None \
            else crc_override
        return can.Message(arbitration_id=spec.frame_id, is_extended_id=False, dlc=8,
                           data=payload, check=False)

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
            known = isinstance(arbitration_id, int) and arbitration_id in self._by_id
            spec = self._by_id.get(arbitration_id) if known else None
            return Decoded(arbitration_id if isinstance(arbitration_id, int) else -1,
                           spec.name if spec else None, None,
                           (FrameError.WRONG_DLC if known else FrameError.UNKNOWN_ID,))

    def _decode(self, msg: can.Message) -> Decoded:
        arbitration_id = msg.arbitration_id
        if msg.is_error_frame:
            return Decoded(arbitration_id, None, None, (FrameError.ERROR_FRAME,))
        if msg.is_extended_id:
            return Decoded(arbitration_id, None, None, (FrameError.EXTENDED_ID,))
        spec = self._by_id.get(arbitration_id)
        name = spec.name if spec is not None else None
        if msg.is_remote_frame:
            return Decoded(arbitration_id, name, None, (FrameError.REMOTE_FRAME,))
        if spec is None:
            return Decoded(arbitration_id, None, None, (FrameError.UNKNOWN_ID,))
        data = msg.data
        if msg.dlc != PROTECTED_PAYLOAD_BYTES or data is None \
                or len(data) != PROTECTED_PAYLOAD_BYTES:
            return Decoded(arbitration_id, name, None, (FrameError.WRONG_DLC,))
        payload = bytes(data)
        signals: dict[str, float] = spec.fast.unpack(payload) if spec.fast is not None \
            else spec.message.decode(payload, decode_choices=False,
                                     scaling=True)  # type: ignore[assignment]
        errors: list[FrameError] = []
        skipped = 0
        if payload[0] != profile2_crc(payload, spec.data_id):
            errors.append(FrameError.BAD_CRC)
        else:
            outcome, skipped = self._rx.check(arbitration_id, counter_of(payload))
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
