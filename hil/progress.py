"""Live progress of a run on the terminal.

On a TTY one status line is redrawn in place about twice a second; otherwise
(a CI log, a pipe) or with ``--quiet`` a plain line is printed every
``plain_interval_s`` of wall time, so logs stay readable and grep-able.
Each line shows sim time and its ratio to wall time, speed, torque, the
temperatures, SOC and each gate's state.
"""

from __future__ import annotations

from typing import TextIO

from hil.executive import Snapshot
from hil.units import ZERO_C_K

_SHORT = {"PASS": "ok", "FAIL": "FAIL", "PENDING": "..", "NOT_EXERCISED": "-",
          "INCONCLUSIVE": "?"}


def format_line(s: Snapshot, *, with_gates: bool = True) -> str:
    ratio = s.sim_time_s / s.wall_elapsed_s if s.wall_elapsed_s > 0 else 0.0
    pct = 100.0 * s.sim_time_s / s.duration_s if s.duration_s > 0 else 0.0
    parts = [
        f"t={s.sim_time_s:7.1f}/{s.duration_s:.0f}s ({pct:3.0f}%, x{ratio:4.1f})",
        f"v={s.speed_kmh:5.1f}km/h",
        f"tq={s.motor_torque_nm:5.1f}Nm",
        f"iq={s.iq_ref_a:5.1f}A" + ("(safe)" if s.safe_state else ""),
        f"Tw={s.winding_temp_k - ZERO_C_K:5.1f}C",
        f"Tc={s.case_temp_k - ZERO_C_K:5.1f}C",
        f"Tb={s.pack_temp_k - ZERO_C_K:4.1f}C",
        f"SOC={s.soc_pct:5.1f}%",
        f"rx={s.counters.frames_rx} tx={s.counters.frames_tx}",
    ]
    if s.counters.frames_invalid:
        parts.append(f"bad={s.counters.frames_invalid}")
    if with_gates and s.gates:
        gates = " ".join(f"{name}:{_SHORT.get(str(v), str(v))}" for name, v in s.gates.items())
        parts.append(f"| {gates}")
    return " ".join(parts)


class ConsoleProgress:
    """Callable handed to the executive; writes to ``stream`` (stderr by default)."""

    def __init__(self, stream: TextIO, *, tty: bool, quiet: bool = False,
                 plain_interval_s: float = 10.0) -> None:
        self.stream = stream
        self.live = tty and not quiet
        self.plain_interval_s = plain_interval_s
        self._last_plain_s = -1e9
        self._width = 0

    def __call__(self, snapshot: Snapshot) -> None:
        if self.live:
            line = format_line(snapshot)
            pad = max(0, self._width - len(line))
            self._width = len(line)
            self.stream.write("\r" + line + " " * pad)
            self.stream.flush()
        elif snapshot.wall_elapsed_s - self._last_plain_s >= self.plain_interval_s:
            self._last_plain_s = snapshot.wall_elapsed_s
            self.stream.write(format_line(snapshot) + "\n")
            self.stream.flush()

    def close(self) -> None:
        if self.live and self._width:
            self.stream.write("\n")
            self.stream.flush()
