"""The executive takes the plant stepper its time mode needs, and names the mismatch otherwise.

LOCKSTEP steps the plant a control period per dispatch (``period``); REALTIME and SCALED
just the ticks that have become due (``advance``); ``plant.realtime.PeriodStepper`` does
both, ``plant.realtime.TickStepper`` neither. Handing the executive a stepper without what
its mode needs is a configuration error raised before any frame is sent.
"""

from __future__ import annotations

from collections.abc import Iterator

import can
import numpy as np
import pytest

from hil.codec import Codec
from hil.errors import ConfigError
from hil.executive import ExecConfig, Executive
from hil.gates import GateSet
from hil.mcaplog.sink import NullLogSink
from hil.records import RunInfo
from plant.params import default_params
from plant.realtime import PeriodStepper, TickStepper
from plant.state import initial_state

pytestmark = pytest.mark.heavy  # JAX compilations: not in --fast


@pytest.fixture(scope="module")
def period_stepper() -> PeriodStepper:
    params = default_params()
    return PeriodStepper(params, initial_state(params), 10)


@pytest.fixture(scope="module")
def tick_stepper() -> TickStepper:
    params = default_params()
    return TickStepper(params, initial_state(params))


@pytest.fixture
def bus() -> Iterator[can.BusABC]:
    b = can.Bus(interface="virtual", channel="executive-steppers", receive_own_messages=False)
    yield b
    b.shutdown()


def _executive(bus: can.BusABC, stepper: object, time_mode: str) -> Executive:
    info = RunInfo(scenario="t", time_mode=time_mode, time_scale=1, tick_hz=1000.0,
                   duration_s=1.0, required_gates=(), thresholds={})
    row0 = np.zeros(len(stepper.index))  # type: ignore[attr-defined]
    return Executive(bus, Codec.load(), stepper, row0,  # type: ignore[arg-type]
                     ExecConfig(time_mode=time_mode, duration_s=1.0), NullLogSink(),
                     GateSet(info))


@pytest.mark.parametrize("time_mode", ["REALTIME", "SCALED"])
def test_paced_modes_refuse_a_tick_stepper(bus: can.BusABC, time_mode: str,
                                           tick_stepper: TickStepper) -> None:
    stepper = tick_stepper
    with pytest.raises(ConfigError,
                       match=rf"{time_mode} needs a plant stepper with an advance\(\)"):
        _executive(bus, stepper, time_mode)


def test_lockstep_refuses_a_tick_stepper(bus: can.BusABC, tick_stepper: TickStepper) -> None:
    stepper = tick_stepper
    with pytest.raises(ConfigError, match=r"LOCKSTEP needs a plant stepper with a period\(\)"):
        _executive(bus, stepper, "LOCKSTEP")


@pytest.mark.parametrize("time_mode", ["LOCKSTEP", "REALTIME", "SCALED"])
def test_the_period_stepper_serves_every_mode(bus: can.BusABC, time_mode: str,
                                              period_stepper: PeriodStepper) -> None:
    ex = _executive(bus, period_stepper, time_mode)
    assert ex.counters.frames_tx == 0 and ex.stop_reason == "completed"
