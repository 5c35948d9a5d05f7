"""scripts/with-vcan and scripts/sealed, run as real processes with stdin closed.

The user-mode Linux tests boot Debian's ``linux.uml`` for real (about 3-5 s each);
they skip, naming the packages, only where ``user-mode-linux`` is not installed
(scripts/bootstrap installs it when run as root, so CI runs them).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.heavy  # JAX compilations or real runs: not in --fast

REPO = Path(__file__).resolve().parent.parent
WITH_VCAN = REPO / "scripts" / "with-vcan"
SEALED = REPO / "scripts" / "sealed"
TIMEOUT_S = 180.0

needs_uml = pytest.mark.skipif(
    shutil.which("linux.uml") is None or shutil.which("insmod") is None,
    reason="needs Debian's user-mode-linux and kmod (scripts/bootstrap installs them as root)")


def run(argv: list[str | os.PathLike[str]], *, env: dict[str, str] | None = None,
        cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """Run a script as CI does: no terminal, stdin closed, output captured."""
    full_env = dict(os.environ)
    if env:
        full_env.update(env)
    return subprocess.run([str(a) for a in argv], stdin=subprocess.DEVNULL, capture_output=True,
                          text=True, env=full_env, cwd=cwd, timeout=TIMEOUT_S, check=False)


def interfaces_from_net_dev(text: str) -> list[str]:
    """Interface names from the text of ``/proc/<pid>/net/dev``."""
    return [line.split(":", 1)[0].strip() for line in text.splitlines()[2:] if ":" in line]


# --------------------------------------------------------------------------- scripts/sealed

def test_sealed_namespace_has_only_loopback_and_the_multicast_route() -> None:
    res = run([SEALED, "sh", "-c", "cat /proc/self/net/dev; echo ROUTES; cat /proc/self/net/route"])
    assert res.returncode == 0, res.stderr
    net_dev, routes = res.stdout.split("ROUTES\n")
    assert interfaces_from_net_dev(net_dev) == ["lo"]
    rows = [line.split() for line in routes.splitlines()[1:]]
    # 224.0.0.0/4 on lo: destination 000000E0, mask 000000F0 (little-endian hex)
    assert any(r[0] == "lo" and r[1] == "000000E0" and r[7] == "000000F0" for r in rows), routes
    assert all(r[0] == "lo" for r in rows), routes


def test_sealed_loopback_is_up_and_carries_multicast() -> None:
    # a real UDP multicast datagram to the bench's group, sent and received inside the namespace
    code = (
        "import socket, struct\n"
        "group, port = '239.74.163.2', 43113\n"
        "rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)\n"
        "rx.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)\n"
        "rx.bind((group, port))\n"
        "mreq = struct.pack('4s4s', socket.inet_aton(group), socket.inet_aton('127.0.0.1'))\n"
        "rx.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, mreq)\n"
        "rx.settimeout(5)\n"
        "tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)\n"
        "tx.sendto(b'sealed-ping', (group, port))\n"
        "print(rx.recv(64).decode())\n"
    )
    res = run([SEALED, sys.executable, "-c", code])
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "sealed-ping"


def test_sealed_returns_the_command_exit_code_and_output() -> None:
    res = run([SEALED, "sh", "-c", "echo to-out; echo to-err >&2; exit 3"])
    assert res.returncode == 3
    assert res.stdout == "to-out\n"
    assert res.stderr == "to-err\n"


def test_sealed_without_a_command_is_a_usage_error() -> None:
    res = run([SEALED])
    assert res.returncode == 2
    assert "usage: scripts/sealed COMMAND" in res.stderr
    assert "no COMMAND given" in res.stderr


@pytest.mark.skipif(shutil.which("unshare") is None, reason="needs unshare (util-linux)")
def test_sealed_refuses_clearly_when_no_namespace_can_be_made(tmp_path: Path) -> None:
    # In a user namespace whose limit of network namespaces is 0, `unshare -n` must fail:
    # the script has to say so and must not run the command unsealed.
    marker = tmp_path / "ran"
    probe = run(["unshare", "-r", "sh", "-c", "echo 0 > /proc/sys/user/max_net_namespaces"])
    if probe.returncode != 0:
        pytest.skip(f"cannot limit network namespaces in a user namespace here: {probe.stderr}")
    res = run(["unshare", "-r", "sh", "-c",
               'echo 0 > /proc/sys/user/max_net_namespaces && exec "$0" touch "$1"',
               SEALED, marker])
    assert res.returncode == 69, (res.stdout, res.stderr)
    assert "cannot make a private network namespace" in res.stderr
    assert not marker.exists()


# ------------------------------------------------------------------------ scripts/with-vcan

def test_with_vcan_without_a_command_is_a_usage_error() -> None:
    res = run([WITH_VCAN])
    assert res.returncode == 2
    assert "usage: scripts/with-vcan COMMAND" in res.stderr


def test_with_vcan_rejects_an_unknown_mode() -> None:
    res = run([WITH_VCAN, "true"], env={"WITH_VCAN_MODE": "sometimes"})
    assert res.returncode == 2
    assert "WITH_VCAN_MODE must be auto, host or uml" in res.stderr


def test_with_vcan_names_a_missing_kernel() -> None:
    res = run([WITH_VCAN, "true"], env={"WITH_VCAN_MODE": "uml",
                                        "WITH_VCAN_KERNEL": "/nonexistent/linux.uml"})
    assert res.returncode == 69
    assert "WITH_VCAN_KERNEL=/nonexistent/linux.uml is not an executable file" in res.stderr


def test_with_vcan_host_mode_never_boots_a_kernel() -> None:
    # In a fresh namespace without vcan0: either this kernel can create vcan0 (then the command
    # sees it) or the script refuses with exit 69 and does not fall back to user-mode Linux.
    if shutil.which("unshare") is None:
        pytest.skip("needs unshare (util-linux)")
    res = run(["unshare", "-n", WITH_VCAN, "cat", "/proc/self/net/dev"],
              env={"WITH_VCAN_MODE": "host"})
    if res.returncode == 0:
        assert "vcan0" in interfaces_from_net_dev(res.stdout)
    else:
        assert res.returncode == 69, res.stderr
        assert "cannot create one" in res.stderr
        assert "user-mode Linux" in res.stderr


@needs_uml
def test_with_vcan_runs_the_command_in_user_mode_linux(tmp_path: Path) -> None:
    tricky_args = ["a b", "$HOME", "it's", '"q"', "*", ""]
    env = {"WITH_VCAN_MODE": "uml", "HIL_TEST_VALUE": "x y $z 'q'", "JAX_PLATFORMS": "cpu"}
    script = ('cat /proc/self/net/dev; echo ARGS; for a in "$@"; do printf "[%s]\\n" "$a"; done; '
              'echo ENV; printf "%s|%s|%s\\n" "$HIL_TEST_VALUE" "$JAX_PLATFORMS" "$PWD"; '
              'echo to-err >&2; exit 7')
    res = run([WITH_VCAN, "sh", "-c", script, "sh", *tricky_args], env=env, cwd=tmp_path)
    assert res.returncode == 7, res.stderr
    net_dev, rest = res.stdout.split("ARGS\n")
    args, env_line = rest.split("ENV\n")
    assert interfaces_from_net_dev(net_dev) == ["lo", "vcan0"]
    assert args.splitlines() == [f"[{a}]" for a in tricky_args]
    assert env_line == f"x y $z 'q'|cpu|{tmp_path}\n"
    assert "to-err\n" in res.stderr
    boot = re.search(r"vcan0 up in user-mode Linux \S+ after (\d+) ms", res.stderr)
    assert boot is not None, res.stderr
    assert 0 < int(boot.group(1)) < 120_000


def host_has_avx512() -> bool:
    return " avx512f " in f" {Path('/proc/cpuinfo').read_text()} ".replace("\n", " ")


HWCAP_X86_AVX512_1 = 1 << 2  # glibc's dl_hwcap bit for a usable AVX-512 (x86-64-v4)


@needs_uml
@pytest.mark.skipif(not host_has_avx512(), reason="the host has no AVX-512: nothing to keep off")
def test_with_vcan_keeps_guest_programs_off_avx512() -> None:
    """UML saves 832 bytes of FPU state per guest thread: no guest program may use AVX-512.

    The guest's glibc (PID 1 included, from the kernel command line) must see AVX-512 as
    unusable, and XLA, numpy and OpenBLAS are told to stay on AVX2; the caller's own
    XLA_FLAGS are kept.
    """
    script = ("tr '\\0' '\\n' </proc/1/environ | grep '^GLIBC_TUNABLES='; "
              "/lib64/ld-linux-x86-64.so.2 --list-diagnostics | grep '^dl_hwcap='; "
              'printf "%s|%s|%s\\n" "$XLA_FLAGS" "$NPY_DISABLE_CPU_FEATURES" "$OPENBLAS_CORETYPE"')
    res = run([WITH_VCAN, "sh", "-c", script],
              env={"WITH_VCAN_MODE": "uml", "XLA_FLAGS": "--xla_dump_to=/nonexistent"})
    assert res.returncode == 0, res.stderr
    pid1, hwcap, flags = res.stdout.splitlines()
    assert "-AVX512F" in pid1 and "-AVX512VL" in pid1
    assert int(hwcap.split("=")[1], 16) & HWCAP_X86_AVX512_1 == 0
    xla, npy, blas = flags.split("|")
    assert xla == "--xla_dump_to=/nonexistent --xla_cpu_max_isa=AVX2"
    assert "X86_V4" in npy.split() and blas == "Haswell"


@needs_uml
def test_with_vcan_carries_a_success_and_streams_binary_output(tmp_path: Path) -> None:
    payload = bytes(range(256)) * 64  # every byte value: no \n -> \r\n translation on the way
    src = tmp_path / "payload.bin"
    src.write_bytes(payload)
    res = subprocess.run([str(WITH_VCAN), "cat", str(src)], stdin=subprocess.DEVNULL,
                         capture_output=True, timeout=TIMEOUT_S, check=False,
                         env={**os.environ, "WITH_VCAN_MODE": "uml"})
    assert res.returncode == 0, res.stderr
    assert res.stdout == payload


@needs_uml
def test_with_vcan_reports_a_kernel_that_fails_to_boot(tmp_path: Path) -> None:
    # A stand-in kernel that reports the real version (so the module directory is found)
    # and then dies like a panicking kernel: with-vcan must say so, not pass.
    fake = tmp_path / "linux.uml"
    fake.write_text('#!/bin/sh\n[ "$1" = --version ] && exec linux.uml --version\n'
                    'echo "Kernel panic - not syncing: stand-in kernel"\nexit 1\n')
    fake.chmod(0o755)
    res = run([WITH_VCAN, "touch", tmp_path / "ran"],
              env={"WITH_VCAN_MODE": "uml", "WITH_VCAN_KERNEL": str(fake)})
    assert res.returncode == 70
    assert "the kernel failed to boot or to set up vcan0" in res.stderr
    assert "Kernel panic - not syncing: stand-in kernel" in res.stderr
    assert not (tmp_path / "ran").exists()


@needs_uml
def test_with_vcan_reports_a_command_that_is_not_found() -> None:
    res = run([WITH_VCAN, "/nonexistent/program"], env={"WITH_VCAN_MODE": "uml"})
    assert res.returncode == 127
    assert "/nonexistent/program" in res.stderr


def uml_processes(umid: str) -> list[int]:
    """PIDs of processes whose command line carries ``umid=<umid>``."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if f"umid={umid}".encode() in argv:
            pids.append(int(entry.name))
    return pids


@needs_uml
def test_with_vcan_killed_by_sigkill_leaves_no_kernel_behind() -> None:
    # pytest's timeouts and CI runners kill with SIGKILL: no trap runs, yet the guest must go.
    proc = subprocess.Popen([str(WITH_VCAN), "sleep", "120"], stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "WITH_VCAN_MODE": "uml"})
    umid = f"with-vcan-{proc.pid}"
    try:
        assert proc.stderr is not None
        line = proc.stderr.readline()  # the guest announces itself once the command runs
        assert "vcan0 up in user-mode Linux" in line, line
        running = uml_processes(umid)
        assert running, "no user-mode Linux process found while the command runs"
        init_dirs = {arg for pid in running[:1]
                     for arg in (Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0"))
                     if arg.startswith(b"uml_dir=")}
        proc.kill()
        proc.wait(timeout=10)
        deadline = time.monotonic() + 15.0
        while uml_processes(umid) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert uml_processes(umid) == [], "user-mode Linux outlived a SIGKILLed with-vcan"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        if proc.stderr:
            proc.stderr.close()
    for arg in init_dirs:  # the EXIT trap could not remove its temporary directory
        shutil.rmtree(arg.split(b"=", 1)[1].decode(), ignore_errors=True)


@needs_uml
def test_with_vcan_reports_a_module_that_does_not_load(tmp_path: Path) -> None:
    # A module directory whose modules.dep is real but whose .ko files are empty: insmod
    # fails inside the guest, and with-vcan must name the module instead of running the command.
    real = Path("/usr/lib/uml/modules")
    versions = sorted(p for p in real.iterdir() if (p / "modules.dep").is_file())
    assert versions, f"user-mode-linux is installed but {real} has no module directory"
    moddir = tmp_path / "modules"
    moddir.mkdir()
    dep_lines = [line for line in (versions[-1] / "modules.dep").read_text().splitlines()
                 if "/can" in line.split(":", 1)[0]]
    (moddir / "modules.dep").write_text("\n".join(dep_lines) + "\n")
    for line in dep_lines:
        ko = moddir / line.split(":", 1)[0]
        ko.parent.mkdir(parents=True, exist_ok=True)
        ko.write_bytes(b"")
    res = run([WITH_VCAN, "touch", tmp_path / "ran"],
              env={"WITH_VCAN_MODE": "uml", "WITH_VCAN_MODULES": str(moddir)})
    assert res.returncode == 70, res.stderr
    assert re.search(r"setup failed: insmod \S+/can(-dev)?\.ko", res.stderr), res.stderr
    assert not (tmp_path / "ran").exists()
