"""Codec cost per frame, the DBC-compiled fast path against cantools' packing, in one run.

Run: .venv/bin/python benchmarks/bench_codec.py [--frames N]
Prints median and p99 per call in microseconds for encode (range checks, packing, E2E CRC)
and decode (the never-raise path), once with the fast path of ``hil/fastpack.py`` and once
with the same codec packing and unpacking through cantools, and the breakdown of one encode.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from functools import partial

import crccheck.crc

from hil.codec import Codec
from hil.e2e import profile2_crc

SIGNALS: dict[str, dict[str, float]] = {
    "MCU_Command": {"AssistState": 1, "IqRequest": 12.34, "AssistTorqueRequest": -5.67,
                    "DerateFactor": 0.75, "ClockCounterEcho": 9},
    "BENCH_Wheel": {"WheelSpeed": 25.0, "WheelPulseCount": 1234},
    "BENCH_Motor": {"MotorSpeed": 3000.0, "IqMeasured": 20.0, "MotorCaseTemp": 70.0},
    "BENCH_Clock": {"RunState": 1, "SimTime": 123456, "TimeMode": 2, "TimeScale": 1},
}


def _time(fn: Callable[[], object], n: int) -> tuple[float, float]:
    samples = []
    for _ in range(n):
        t0 = time.perf_counter_ns()
        fn()
        samples.append(time.perf_counter_ns() - t0)
    samples.sort()
    return statistics.median(samples) / 1e3, samples[int(0.99 * (n - 1))] / 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=20000)
    n = parser.parse_args().frames
    print(f"{'message':<14} {'path':<9} {'encode p50':>10} {'p99':>7} {'decode p50':>10} "
          f"{'p99':>7}  (us)")
    for name, signals in SIGNALS.items():
        for path in ("fast", "cantools"):
            codec, rx = Codec.load(), Codec.load()
            if path == "cantools":
                for c in (codec, rx):
                    object.__setattr__(c._spec(name), "fast", None)
            enc = _time(partial(codec.encode, name, signals), n)
            frames = [codec.encode(name, signals) for _ in range(n)]
            it = iter(frames)
            dec = _time(lambda it=it, rx=rx: rx.decode(next(it)), n)  # type: ignore[misc]
            print(f"{name:<14} {path:<9} {enc[0]:>10.1f} {enc[1]:>7.1f} {dec[0]:>10.1f} "
                  f"{dec[1]:>7.1f}")
    codec = Codec.load()
    msg = codec.db.get_message_by_name("MCU_Command")
    data = {**SIGNALS["MCU_Command"], "MCU_Command_CRC": 0, "MCU_Command_Counter": 0}
    payload = msg.encode(data, strict=False)
    crc_input = bytes(payload[1:]) + bytes([0x11])
    parts: list[tuple[str, Callable[[], object]]] = [
        ("cantools Message.encode(strict=False)", lambda: msg.encode(data, strict=False)),
        ("cantools Message.encode(strict=True)", lambda: msg.encode(data)),
        ("profile2_crc (hil.e2e, table)", lambda: profile2_crc(payload, 0x11)),
        ("crccheck Crc8Autosar.calc, 8 bytes", lambda: crccheck.crc.Crc8Autosar.calc(crc_input)),
    ]
    print("breakdown of one MCU_Command encode (p50 us):")
    for label, fn in parts:
        print(f"  {label:<40} {_time(fn, n)[0]:.1f}")

if __name__ == "__main__":
    main()
