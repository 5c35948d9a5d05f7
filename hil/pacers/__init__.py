"""One pacer per time mode: what decides when the plant steps and when frames go out.

- :class:`~hil.pacers.lockstep.LockstepPacer`: one period per ``MCU_Command``
  echoing the newest clock, as fast as both sides can go;
- :class:`~hil.pacers.realtime.RealtimePacer`: absolute wall-clock deadlines
  (REALTIME); :class:`~hil.pacers.realtime.ScaledPacer`: the same N times faster.

Each drives the orchestrator (:class:`hil.executive.Executive`) through the
:class:`~hil.pacers.base.RunLoop` protocol and the plant through a stepper.
"""
