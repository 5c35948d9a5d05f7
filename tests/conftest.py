"""Shared test set-up: float64 JAX, SocketCAN / sealed-namespace markers, leak checks."""

from __future__ import annotations

import os
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

os.environ.setdefault("JAX_ENABLE_X64", "1")
os.environ.setdefault(
    "XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false")

REPO = Path(__file__).resolve().parent.parent
FILES = Path(__file__).resolve().parent / "files"


def net_interfaces() -> list[str]:
    """Interfaces of *this process's* network namespace (``/sys/class/net`` may be stale)."""
    names = []
    with open("/proc/self/net/dev") as f:
        for line in f.readlines()[2:]:
            names.append(line.split(":", 1)[0].strip())
    return names


def in_sealed_namespace() -> bool:
    """True when the only interface is loopback and multicast is routed onto it."""
    if net_interfaces() != ["lo"]:
        return False
    with open("/proc/self/net/route") as f:
        rows = [line.split() for line in f.readlines()[1:]]
    # 224.0.0.0/4 is destination 000000E0 with mask 000000F0 (little-endian hex)
    return any(r[0] == "lo" and r[1] == "000000E0" and r[7] == "000000F0" for r in rows)


def has_vcan0() -> bool:
    return "vcan0" in net_interfaces()


def pytest_configure(config: pytest.Config) -> None:
    import jax

    jax.config.update("jax_enable_x64", True)
    # the bench's compilation cache ($HIL_JAX_CACHE, hil.plant_adapter) for the tests' own
    # programs too: the plant's tests compile the same offline runs again and again (the
    # verification's cycle, its stand-in CLI run, the runner's and the rider's checks),
    # 5 to 20 s each, and the two xdist workers each compile what the other already has.
    # Measured: test_plant_{verify,rider_states,runner,step} in one process 155 s without
    # it, 128 s starting from an empty cache. The traced-program cache (plant.programs)
    # stays off: the plant's tests trace, as plant/README.md says.
    from hil.plant_adapter import compilation_cache_dir

    cache = compilation_cache_dir()
    if cache is not None:
        jax.config.update("jax_compilation_cache_dir", str(cache))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


def _shared_fixtures(item: pytest.Item) -> list[str]:
    """The module- or session-scoped fixtures of the project's own (not pytest's, such as
    tmp_path_factory) that a test uses: those that run once for many tests."""
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return []
    return sorted(name for name, defs in info.name2fixturedefs.items()
                  if defs and defs[-1].scope in ("module", "session") and defs[-1].baseid)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    sealed = in_sealed_namespace()
    vcan = has_vcan0()
    for item in items:
        # under pytest-xdist (scripts/test, --dist loadgroup) the tests of a module that
        # share its module-scoped fixtures (a soak run, a campaign) stay on one worker, so
        # each fixture runs once; every other test goes wherever a worker is free
        if _shared_fixtures(item) and item.module is not None:
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))
        if "sealed" in item.keywords and not sealed:
            item.add_marker(pytest.mark.skip(
                reason="needs a private loopback-only network namespace so that no "
                       "udp_multicast frame leaves the machine: run via scripts/sealed"))
        if "vcan" in item.keywords and not vcan:
            item.add_marker(pytest.mark.skip(
                reason="needs SocketCAN vcan0: run via scripts/with-vcan "
                       "(boots a user-mode Linux kernel where the host has no CAN)"))


@pytest.fixture(autouse=True)
def _no_leaks() -> Iterator[None]:
    """Fail a test that leaves a thread running (buses and processes leak threads too)."""
    before = set(threading.enumerate())
    yield
    leaked = [t for t in threading.enumerate()
              if t not in before and t.is_alive() and not t.daemon]
    for t in leaked:
        t.join(timeout=2.0)
    leaked = [t for t in leaked if t.is_alive()]
    assert not leaked, f"threads leaked by the test: {[t.name for t in leaked]}"
