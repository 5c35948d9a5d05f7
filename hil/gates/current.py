"""Current gates: ``current_cap`` (the assist cap) and ``derating`` (the thermal envelope)."""

from __future__ import annotations

import math
from collections import deque
from typing import Any, ClassVar

from hil.gates.base import Gate
from hil.gates.icd import command_values
from hil.gates.sample import Sample
from hil.icdmap import COMMAND
from hil.records import DIRECTION_RX, FrameRecord, PeriodRecord

IQ_CAP_A = 28.57  # gates.md: 12 Nm / 0.42 Nm/A


class CurrentCap(Gate):
    """abs(iq) <= 28.57 A + 0.5 A at all times, for the true current and for the request.

    Checked on every plant period (``iq_peak_abs_a``: the largest true
    q-axis current over the period's ticks, so no peak between samples is
    missed) and on every trusted ``MCU_Command`` (``IqRequest``). "Time at
    the cap" is the fraction of periods whose peak true current is within
    ``margin_a`` of the cap or above it. The cap is an invariant, so the gate
    is exercised by any run with plant records; a bench fault cannot make
    the controller request, or the plant carry, more current, so violations
    are never excused.
    """

    name = "current_cap"
    defaults: ClassVar[dict[str, float]] = {
        "cap_a": IQ_CAP_A,
        "margin_a": 0.5,
    }
    positive = frozenset({"cap_a"})
    non_negative = frozenset({"margin_a"})
    frames = ((DIRECTION_RX, COMMAND),)

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.limit_a = self.th["cap_a"] + self.th["margin_a"]
        self.peak_a = 0.0
        self.peak_time_s: float | None = None
        self.peak_req_a = 0.0
        self.peak_req_time_s: float | None = None
        self.periods = 0
        self.at_cap = 0

    def on_frame(self, rec: FrameRecord) -> None:
        v = command_values(self.icd, rec)
        if v is None or rec.sim_time_s < 0.0:
            return
        iq = abs(v[1])
        if iq > self.peak_req_a:
            self.peak_req_a, self.peak_req_time_s = iq, rec.sim_time_s
        if iq > self.limit_a:
            self.violate(rec.seq, rec.sim_time_s, {"what": "IqRequest", "iq_abs_a": iq,
                                                   "limit_a": self.limit_a})

    def on_period(self, rec: PeriodRecord) -> None:
        iq = rec.iq_peak_abs_a
        self.periods += 1
        self.exercise(rec.seq, rec.sim_time_s)
        if iq > self.peak_a:
            self.peak_a, self.peak_time_s = iq, rec.sim_time_s
        if iq >= self.th["cap_a"] - self.th["margin_a"]:
            self.at_cap += 1
        if iq > self.limit_a:
            self.violate(rec.seq, rec.sim_time_s, {"what": "true iq", "iq_abs_a": iq,
                                                   "limit_a": self.limit_a})

    def figures(self) -> dict[str, Any]:
        return {
            "peak_iq_abs_a": self.peak_a, "peak_iq_time_s": self.peak_time_s,
            "peak_iq_request_abs_a": self.peak_req_a,
            "peak_iq_request_time_s": self.peak_req_time_s,
            "time_at_cap_fraction": self.at_cap / self.periods if self.periods else None,
            "limit_a": self.limit_a,
        }


class Derating(Gate):
    """Once the sensed case exceeds 340 K, iq stays under the derating envelope (1.0 s to respond).

    Envelope: ``E(t) = cap_a * clamp((derate_end_k - T_case(t)) / (derate_end_k -
    derate_start_k), 0, 1)``, sampled at the end of every plant period from
    ``case_temp_k`` (the case node the sensor reads; the ``MotorCaseTemp``
    frame carries it quantized to 0.1 K, i.e. 0.14 A of envelope, well
    inside the margin). The 1.0 s allowance: the current of a period
    ``[t0, t1]`` is held against the largest envelope sampled over
    ``[t0 - response_s, t1]``, so the controller may lag the temperature by up
    to ``response_s``. Violation: ``iq_peak_abs_a`` above that plus
    ``margin_a``, checked from the first period whose case temperature is
    above ``derate_start_k`` on (the engage; its time and the winding
    temperature at it are interpolated linearly between the two plant
    records around it). A bench fault within ``response_s`` + one period
    before a violation excuses it. Medians are of abs(true iq) at period
    ends, before and after the engage. NOT_EXERCISED: the case never passed
    ``derate_start_k``.
    """

    name = "derating"
    inputs = ("case_temp",)  # a falsified MotorCaseTemp excuses it (faults.md)
    defaults: ClassVar[dict[str, float]] = {
        "derate_start_k": 340.0,
        "derate_end_k": 360.0,
        "cap_a": IQ_CAP_A,
        "margin_a": 0.5,
        "response_s": 1.0,
    }
    positive = frozenset({"derate_start_k", "derate_end_k", "cap_a"})
    non_negative = frozenset({"margin_a", "response_s"})

    @classmethod
    def check_thresholds(cls, thresholds: Any) -> str | None:
        problem = super().check_thresholds(thresholds)
        if problem is None and thresholds["derate_end_k"] <= thresholds["derate_start_k"]:
            return "derate_end_k must be above derate_start_k"
        return problem

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.engaged = False
        self.engage: dict[str, float] = {}
        self.prev: PeriodRecord | None = None
        self.iq_before = Sample()  # |iq| per period: exact medians in bounded memory
        self.iq_after = Sample()
        self.window: deque[tuple[float, float]] = deque()  # (period end, envelope), max first
        self.worst_excess_a: float | None = None
        self.worst_time_s: float | None = None
        self.peak_case_k = -math.inf

    def envelope_a(self, case_temp_k: float) -> float:
        span = self.th["derate_end_k"] - self.th["derate_start_k"]
        frac = (self.th["derate_end_k"] - case_temp_k) / span
        return self.th["cap_a"] * min(1.0, max(0.0, frac))

    def _engage(self, rec: PeriodRecord) -> None:
        start_k = self.th["derate_start_k"]
        t1, c1, w1 = rec.sim_time_s, rec.case_temp_k, rec.winding_temp_k
        t, w = t1, w1
        p = self.prev
        if p is not None and p.case_temp_k <= start_k < c1:
            f = (start_k - p.case_temp_k) / (c1 - p.case_temp_k)
            t = p.sim_time_s + f * (t1 - p.sim_time_s)
            w = p.winding_temp_k + f * (w1 - p.winding_temp_k)
            c = start_k
        else:
            c = c1
        self.engaged = True
        self.engage = {"engage_time_s": t, "case_temp_at_engage_k": c,
                       "winding_temp_at_engage_k": w, "winding_case_offset_k": w - c}
        self.exercise(rec.seq, rec.sim_time_s, dict(self.engage))

    def on_period(self, rec: PeriodRecord) -> None:
        self.peak_case_k = max(self.peak_case_k, rec.case_temp_k)
        env = self.envelope_a(rec.case_temp_k)
        win = self.window
        while win and win[-1][1] <= env:
            win.pop()
        win.append((rec.sim_time_s, env))
        horizon_s = self.ctx.period_start_s - self.th["response_s"]
        while len(win) > 1 and win[0][0] < horizon_s:
            win.popleft()
        if not self.engaged and rec.case_temp_k > self.th["derate_start_k"]:
            self._engage(rec)
        self.prev = rec
        if not self.engaged:
            self.iq_before.append(abs(rec.iq_a))
            return
        self.iq_after.append(abs(rec.iq_a))
        allowed = win[0][1]
        excess = rec.iq_peak_abs_a - allowed
        if self.worst_excess_a is None or excess > self.worst_excess_a:
            self.worst_excess_a, self.worst_time_s = excess, rec.sim_time_s
        if excess > self.th["margin_a"]:
            self.violate(rec.seq, rec.sim_time_s, {
                "iq_peak_abs_a": rec.iq_peak_abs_a, "envelope_a": allowed,
                "excess_a": excess, "margin_a": self.th["margin_a"],
                "case_temp_k": rec.case_temp_k},
                window_s=self.th["response_s"] + self.icd.control_period_s)

    def figures(self) -> dict[str, Any]:
        before = self.iq_before.percentiles([50.0])[0]
        after = self.iq_after.percentiles([50.0])[0]
        return {
            "engage_time_s": self.engage.get("engage_time_s"),
            "case_temp_at_engage_k": self.engage.get("case_temp_at_engage_k"),
            "winding_temp_at_engage_k": self.engage.get("winding_temp_at_engage_k"),
            "winding_case_offset_k": self.engage.get("winding_case_offset_k"),
            "median_iq_before_a": before,
            "median_iq_after_a": after,
            "worst_envelope_excess_a": self.worst_excess_a,
            "worst_envelope_excess_time_s": self.worst_time_s,
            "peak_case_temp_k": self.peak_case_k if math.isfinite(self.peak_case_k) else None,
        }
