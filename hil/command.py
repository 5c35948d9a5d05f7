"""What the controller last asked for, and the safe state when it stops asking.

The bench applies the newest valid command's current request (the binding's
``current_request``, or its ``torque_request`` over ``nm_per_a``: ``IqRequest`` of
``MCU_Command`` in the bench's own ICD); when no
valid command has arrived for more than ``timeout_s`` of sim time the power
stage goes to its safe state (current reference 0). The tracker also follows
the LOCKSTEP handshake: which ``BENCH_Clock`` counter is awaiting its echo and
whether a command echoing it has arrived.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from hil.icdmap import IcdMap


class CommandTracker:
    """The controller's newest valid command and the clock echo it carried."""

    def __init__(self, timeout_s: float, icd: IcdMap) -> None:
        self.timeout_s = timeout_s
        self.icd = icd
        self._echo = icd.clock_echo_signal or ""
        self.iq_a = 0.0
        self.last_valid_s = -math.inf  # sim time of the newest valid command
        self.got_any = False  # any MCU_Command at all (the handshake's end)
        self.awaiting_echo: int | None = None  # counter of the clock frame just sent
        self.echo_seen = False

    def clock_sent(self, counter: int | None) -> None:
        """A ``BENCH_Clock`` with this alive counter went out (None: stop awaiting)."""
        self.awaiting_echo = counter
        self.echo_seen = False

    def on_command(self, signals: Mapping[str, float], valid: bool, sim_time_s: float) -> None:
        """A decoded ``MCU_Command``: ``valid`` when it had no decode error."""
        self.got_any = True
        if valid:
            self.iq_a = self.icd.current_a(signals)
            self.last_valid_s = sim_time_s
        echo = int(signals.get(self._echo, -1))
        if self.awaiting_echo is not None and echo == self.awaiting_echo:
            self.echo_seen = True

    def reference(self, sim_time_s: float) -> tuple[float, bool]:
        """The current reference for a tick starting at ``sim_time_s``, and whether it is safe."""
        safe = sim_time_s - self.last_valid_s > self.timeout_s
        return (0.0 if safe else self.iq_a), safe
