"""hil.sparecpu: a CPU to spare by /proc/loadavg's runnable count; LOCKSTEP spins only then."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import pytest

from hil.pacers.lockstep import LockstepPacer
from hil.sparecpu import LOADAVG, SpareCpu


def loadavg(tmp_path: Path, text: str) -> str:
    path = tmp_path / "loadavg"
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize(("running", "cpus", "spare"), [
    (1, 2, True), (2, 2, True), (3, 2, False), (9, 8, False), (8, 8, True)])
def test_a_cpu_is_to_spare_while_every_runnable_task_has_one(
        tmp_path: Path, running: int, cpus: int, spare: bool) -> None:
    probe = SpareCpu(loadavg(tmp_path, f"0.52 0.61 0.70 {running}/345 12345\n"), cpus=cpus)
    assert probe.probe() is spare
    probe.close()
    assert probe.probe() is False  # closed: never spin


def test_an_unreadable_or_strange_loadavg_means_never_spin(tmp_path: Path) -> None:
    assert SpareCpu(str(tmp_path / "missing"), cpus=64).probe() is False
    assert SpareCpu(loadavg(tmp_path, "garbage\n"), cpus=64).probe() is False
    path = loadavg(tmp_path, "0.1 0.2 0.3 1/10 5\n")
    probe = SpareCpu(path, cpus=64)
    Path(path).write_text("0.1 0.2 0.3\n")  # the file changes under it: no crash, no spin
    assert probe.probe() is False


def test_the_machines_own_loadavg_is_read() -> None:
    many, none = SpareCpu(LOADAVG, cpus=1 << 20), SpareCpu(LOADAVG, cpus=0)
    assert many.probe() is True  # fewer runnable tasks than a million CPUs
    assert none.probe() is False  # this very process is runnable
    many.close()
    none.close()


class _Port:
    """Records each poll's timeout; the answer "arrives" at the ``answer_at``-th poll."""

    def __init__(self, commands: SimpleNamespace, clock: list[int], answer_at: int) -> None:
        self.commands, self.clock, self.answer_at = commands, clock, answer_at
        self.timeouts: list[float] = []

    def poll(self, timeout_s: float) -> bool:
        self.timeouts.append(timeout_s)
        self.clock[0] += 10_000 if timeout_s == 0.0 else 100_000  # a blocking poll: 100 us
        if len(self.timeouts) >= self.answer_at:
            self.commands.echo_seen = True
        return False


def _pacer(spare: bool | None, answer_at: int) -> tuple[LockstepPacer, _Port]:
    clock = [0]
    commands = SimpleNamespace(echo_seen=False)
    port = _Port(commands, clock, answer_at)
    loop = SimpleNamespace(port=port, commands=commands)
    pacer = LockstepPacer(loop, None, None, period_ticks=10, tick_ms=1.0,  # type: ignore[arg-type]
                          timeout_s=1.0, degraded_wait_s=0.1, clock_ns=lambda: clock[0],
                          spare_cpu=None if spare is None else (lambda: spare), spin_s=0.001)
    return pacer, port


def test_with_a_cpu_to_spare_the_wait_for_an_answer_spins() -> None:
    pacer, port = _pacer(spare=True, answer_at=5)
    assert pacer._wait(10_000_000, spin=True)
    assert port.timeouts == [0.0] * 5 and pacer.spun == 1


@pytest.mark.parametrize("spare", [False, None])
def test_without_one_it_blocks(spare: bool | None) -> None:
    pacer, port = _pacer(spare=spare, answer_at=2)
    assert pacer._wait(10_000_000, spin=True)
    assert len(port.timeouts) == 2 and all(t > 0.0 for t in port.timeouts)
    assert pacer.spun == 0


def test_the_spin_ends_after_spin_s_and_the_wait_blocks_on() -> None:
    pacer, port = _pacer(spare=True, answer_at=150)
    assert pacer._wait(10_000_000, spin=True)
    spins = [t for t in port.timeouts if t == 0.0]
    assert len(spins) == 100  # 1 ms of 10 us polls (the fake clock)
    assert port.timeouts[:100] == spins and all(t > 0.0 for t in port.timeouts[100:])


def test_only_the_wait_for_an_answer_spins() -> None:
    pacer, port = _pacer(spare=True, answer_at=3)
    assert pacer._wait(10_000_000)  # spin not asked for (the handshake's and the settle's)
    assert all(t > 0.0 for t in port.timeouts) and pacer.spun == 0
