"""``hil dbc [PATH] [--binding FILE]``: show the CAN database and its worst-case bus load.

With ``--binding FILE`` the binding is checked against the DBC it names (every key, every
mapped signal and its unit; ``docs/binding.md``) and shown: which signal carries which
plant quantity (the conversion from the plant's unit, the range the value is clamped
to), which messages are the command, the status and the clock and which signal carries
each controller quantity (enum states with their raw values), every message's resolved
E2E protection, and the bench's transmit schedule. A binding that does not fit its DBC
exits 3 with one line naming the key.

The DBC is loaded exactly as the bench loads it (cantools strict mode plus the
ICD's E2E checks), so a DBC this command accepts is one the bench accepts.
Bus load: classical CAN, worst-case bit stuffing, inter-frame space included,
from each message's GenMsgCycleTime (see hil.busload for the formula).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from hil.cli.main import EXIT_OK


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("dbc", help="show the CAN database and its bus load",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("path", nargs="?", default=None,
                   help="DBC file (default: the bench's dbc/ebike.dbc)")
    p.add_argument("--binding", default=None, metavar="FILE",
                   help="check this ICD binding (and show the DBC it names)")
    p.add_argument("--bitrate", type=int, default=None, metavar="BIT_PER_S",
                   help="bit rate for the bus load (default: the DBC's Baudrate, else 500000)")
    p.add_argument("--no-signals", action="store_true", help="omit the signal tables")
    p.add_argument("--json", action="store_true", help="print the bus load as JSON instead")
    p.set_defaults(func=run)


def _range(minimum: float | None, maximum: float | None) -> str:
    if minimum is None and maximum is None:
        return ""
    return f"{minimum:.10g}..{maximum:.10g}"


def _choices(choices: Any) -> str:
    if not choices:
        return ""
    return ", ".join(f"{int(k)} {v}" for k, v in sorted(choices.items(), key=lambda kv: kv[0]))


def _print_table(rows: list[list[str]], right: set[int]) -> None:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for n, row in enumerate(rows):
        cells = [c.rjust(w) if i in right else c.ljust(w)
                 for i, (c, w) in enumerate(zip(row, widths, strict=True))]
        print("  " + "  ".join(cells).rstrip())
        if n == 0:
            print("  " + "  ".join("-" * w for w in widths))


def run(args: argparse.Namespace) -> int:
    from hil.busload import bus_load
    from hil.codec import Codec

    binding = None
    if args.binding is not None:
        from hil.binding import load as load_binding
        from hil.errors import ConfigError

        binding = load_binding(args.binding)
        if args.path is not None and Path(args.path).resolve() != binding.dbc_path:
            raise ConfigError(f"hil dbc: {args.path} is not the DBC the binding names "
                              f"({binding.dbc_path}); give one of the two")
    codec = Codec.load(binding.dbc_path, binding.protections) if binding is not None \
        else Codec.load(args.path)
    db = codec.db
    load = bus_load(db, args.bitrate)
    if args.json:
        print(json.dumps({
            "binding": _binding_json(binding) if binding is not None else None,
            "dbc": str(codec.path), "version": codec.dbc_version, "sha256": codec.dbc_sha256,
            "bitrate_bps": load.bitrate_bps,
            "messages": [{"name": m.name, "id": m.frame_id,
                          "extended": codec.is_extended(m.name), "dlc": m.dlc,
                          "e2e": codec.protection(m.name).profile,
                          "cycle_time_ms": m.cycle_time_ms, "frame_bits_worst": m.frame_bits_worst,
                          "frame_time_worst_us": m.frame_time_worst_us,
                          "bits_per_s_worst": m.bits_per_s_worst, "load_worst": m.load_worst}
                         for m in load.messages],
            "total_bits_per_s_worst": load.total_bits_per_s_worst,
            "total_load_worst": load.total_load_worst,
            "total_load_unstuffed": load.total_load_unstuffed,
        }, indent=2))
        return EXIT_OK

    print(f"{codec.path}")
    print(f"  version {codec.dbc_version}   sha256 {codec.dbc_sha256}")
    print(f"  nodes: {', '.join(n.name for n in db.nodes)}   "
          f"{len(db.messages)} messages, {sum(len(m.signals) for m in db.messages)} signals")
    print()
    print("Messages")
    rows = [["ID", "name", "sender -> receivers", "DLC", "cycle ms", "E2E", "Data ID",
             "signals"]]
    for m in db.messages:
        receivers = sorted({r for s in m.signals for r in s.receivers})
        data_id = codec.data_id(m.name)
        rows.append([_id(m), m.name, f"{', '.join(m.senders)} -> "
                     f"{', '.join(receivers)}", str(m.length), str(codec.cycle_time_ms(m.name)),
                     codec.protection(m.name).profile,
                     f"0x{data_id:02X}" if data_id >= 0 else "-", str(len(m.signals))])
    _print_table(rows, right={3, 4, 7})
    if not args.no_signals:
        for m in db.messages:
            print()
            print(f"{m.name} ({_id(m)})")
            rows = [["signal", "start|len", "order", "type", "scale", "offset", "range",
                     "unit", "values"]]
            for s in m.signals:
                rows.append([s.name, f"{s.start}|{s.length}",
                             "intel" if s.byte_order == "little_endian" else "motorola",
                             "s" if s.is_signed else "u",
                             f"{s.scale:g}", f"{s.offset:g}", _range(s.minimum, s.maximum),
                             s.unit or "", _choices(s.choices)])
            _print_table(rows, right={4, 5})
    print()
    print(f"Bus load at {load.bitrate_bps / 1000:g} kbit/s (classical CAN, worst-case bit "
          f"stuffing, inter-frame space included)")
    rows = [["ID", "message", "DLC", "cycle ms", "bits", "frame us", "bit/s", "load %"]]
    for ml in load.messages:
        rows.append([_id(db.get_message_by_name(ml.name)), ml.name, str(ml.dlc),
                     str(ml.cycle_time_ms) if ml.cycle_time_ms else "-",
                     str(ml.frame_bits_worst), f"{ml.frame_time_worst_us:.0f}",
                     f"{ml.bits_per_s_worst:.0f}", f"{100 * ml.load_worst:.2f}"])
    rows.append(["", "total", "", "", "", "", f"{load.total_bits_per_s_worst:.0f}",
                 f"{100 * load.total_load_worst:.2f}"])
    _print_table(rows, right={2, 3, 4, 5, 6, 7})
    print(f"  (without any stuff bits: {100 * load.total_load_unstuffed:.2f} %)")
    if load.not_cyclic:
        print(f"  not cyclic, not counted: {', '.join(load.not_cyclic)}")
    if binding is not None:
        _print_binding(binding, db)
        _print_roles(binding, codec)
    return EXIT_OK


def _id(message: Any) -> str:
    """The frame ID as candump writes it: 3 hex digits, or 8 for a 29-bit ID."""
    return f"0x{message.frame_id:08X}" if message.is_extended_frame else f"0x{message.frame_id:03X}"


def _binding_json(binding: Any) -> dict[str, Any]:
    return {"path": str(binding.path), "bench_node": binding.bench_node,
            "controller_node": binding.controller_node,
            "sensors": [{"quantity": s.quantity, "signal": f"{s.message}.{s.signal}",
                         "unit": s.unit, "plant_output": s.column, "scale": s.scale,
                         "offset": s.offset, "wraps": s.wraps} for s in binding.sensors],
            "unbound": binding.unbound(),
            "icd": binding.icd.to_json(),
            "nm_per_a": binding.nm_per_a,
            "e2e": {name: p.describe() for name, p in binding.protections.items()}}


def _print_binding(binding: Any, db: Any) -> None:
    print()
    print(f"Binding {binding.path}: bench node {binding.bench_node}, controller node "
          f"{binding.controller_node}")
    rows = [["quantity", "signal", "unit", "from plant output", "sent as", "range"]]
    for s in binding.sensors:
        sig = db.get_message_by_name(s.message).get_signal_by_name(s.signal)
        sent = "value" if s.scale == 1.0 else f"value * {s.scale:.10g}"
        if s.offset:
            sent += f" {'+' if s.offset > 0 else '-'} {abs(s.offset):.10g}"
        rows.append([s.quantity, f"{s.message}.{s.signal}", s.unit, s.column,
                     sent + (f" (mod 2^{sig.length})" if s.wraps else ""),
                     "" if s.wraps else _range(sig.minimum, sig.maximum)])
    _print_table(rows, right=set())
    if binding.unbound():
        print(f"  not sent (unbound): {', '.join(binding.unbound())}")


def _print_roles(binding: Any, codec: Any) -> None:
    """The controller's side, the clock, the E2E and the schedule of a binding."""
    from hil.txschedule import Schedule

    for title, fields in (("command", binding.command), ("status", binding.status),
                          ("clock", binding.clock)):
        print()
        if fields is None:
            print("clock: none (the controller runs REALTIME only)")
            continue
        print(f"[{title}] {next(iter(fields.values())).message}")
        rows = [["quantity", "signal", "unit", "values / conversion"]]
        for f in fields.values():
            if f.values is not None:
                how = ", ".join(f"{state}={raw}" for state, raw in f.values.items())
            elif f.role == "torque_request":
                how = (f"current A = value / {binding.nm_per_a:g} Nm/A"
                       + (f" (value * {f.scale:.10g} Nm)" if f.scale != 1.0 else ""))
            else:
                how = "value" if f.scale == 1.0 and f.offset == 0.0 else \
                    f"value * {f.scale:.10g}" + (f" + {f.offset:.10g}" if f.offset else "")
            rows.append([f.role, f"{f.message}.{f.signal}", f.unit or "enum", how])
        _print_table(rows, right=set())
    print()
    print("E2E protection")
    rows = [["message", "protection"]]
    for name, prot in binding.protections.items():
        rows.append([name, prot.describe()])
    _print_table(rows, right=set())
    schedule = Schedule.from_codec(codec, 0.001, binding)
    print()
    print(f"Bench schedule (control period {schedule.control_period_ms} ms; sent in this "
          "order on the ticks that are multiples of the cycle)")
    rows = [["message", "cycle ms"]]
    for name, cycle in zip(schedule.messages, schedule.cycle_ms, strict=True):
        rows.append([name + (" (clock, last)" if name == schedule.clock else ""), str(cycle)])
    _print_table(rows, right={1})
