"""A disk cache of the plant's traced programs, so a bench run does not trace the twin again.

JAX's persistent compilation cache (``jax_compilation_cache_dir``) keeps compiled
executables, but its key is the lowered program: every run still traces the Python
model (``plant.step``'s RK4 substeps, the crossing refinement, the table look-ups) and
lowers it to StableHLO before it can look the executable up. For the bench's period
program that is most of what starting a run costs: 1.2 s of a 4 s run of 1 s
simulated, measured (``plant/README.md``, "Starting a run").

This cache keeps the traced and lowered program itself, serialized by ``jax.export``
(StableHLO bytecode, the format JAX documents for saving a function to call later),
one file per program. A run that finds its file deserializes it and calls it through
``jax.jit(exported.call)``, which lowers a call of the stored module and goes on to the
compilation cache; a run that does not traces and exports the program, writes the file
and calls it the same way, so every run of a cached program computes with the same
compiled code whether its file was found or made (bit for bit: the tests compare).

The key is a SHA-256 over everything the program depends on: the JAX and jaxlib
versions, the source of every module of ``plant`` (a change to the model is a new key),
the program's name, its parameters (every field of the frozen parameter PyTree, arrays
by dtype, shape and bytes, floats by their exact hex) and the shapes and dtypes of its
arguments. Nothing else is baked into a program. A file that cannot be read or
deserialized is reported, removed and made again; a folder that cannot be written, or
an environment without ``flatbuffers`` (which ``jax.export`` serializes with), leaves
the run uncached, never failed.

Off unless :func:`use_cache` names a folder (the bench does, beside its compilation
cache): ``python -m plant.verify``, the offline runner and the plant's tests trace as
before.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import logging
import os
from collections.abc import Callable, Mapping, Sequence
from functools import cache
from pathlib import Path
from typing import Any

import jaxlib
import numpy as np

from plant._jax import jax

log = logging.getLogger(__name__)

SUFFIX = ".jaxexport"
_cache_dir: Path | None = None


def use_cache(folder: Path | str | None) -> None:
    """Keep traced programs in ``folder`` from now on (None: trace every time)."""
    global _cache_dir
    _cache_dir = None if folder is None else Path(folder)


def cache_dir() -> Path | None:
    """The folder :func:`use_cache` set, or None."""
    return _cache_dir


@cache
def _source_digest() -> bytes:
    """SHA-256 of every module of ``plant`` (names and contents, in name order)."""
    h = hashlib.sha256()
    for path in sorted(Path(__file__).parent.glob("*.py")):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.digest()


def _feed(h: Any, obj: Any) -> None:
    """Hash ``obj`` exactly: no two different parameter sets give the same bytes."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        h.update(b"D" + type(obj).__qualname__.encode())
        for f in dataclasses.fields(obj):
            h.update(b"F" + f.name.encode())
            _feed(h, getattr(obj, f.name))
    elif isinstance(obj, bool | int | str) or obj is None:
        h.update(b"S" + type(obj).__name__.encode() + repr(obj).encode())
    elif isinstance(obj, float):
        h.update(b"f" + obj.hex().encode())
    elif isinstance(obj, tuple | list):
        h.update(b"T%d" % len(obj))
        for item in obj:
            _feed(h, item)
    elif isinstance(obj, np.ndarray | np.generic | jax.Array):
        arr = np.asarray(obj)
        h.update(b"A" + arr.dtype.str.encode() + repr(arr.shape).encode())
        h.update(np.ascontiguousarray(arr).tobytes())
    else:
        raise TypeError(f"cannot key a traced program on a {type(obj).__qualname__}")


def program_key(name: str, params: Any, args: Sequence[Any]) -> str:
    """The cache key of program ``name`` built from ``params``, called with ``args``."""
    h = hashlib.sha256()
    h.update(f"jax {jax.__version__} jaxlib {jaxlib.__version__}\n".encode())
    h.update(_source_digest())
    h.update(name.encode())
    _feed(h, params)
    for arg in args:  # arrays or jax.ShapeDtypeStruct: their shape and dtype alone
        h.update(b"arg" + np.dtype(arg.dtype).str.encode() + repr(tuple(arg.shape)).encode())
    return h.hexdigest()


def _load(path: Path) -> Any | None:
    """The exported program in ``path``; None when there is none or it is unusable."""
    from jax import export

    try:
        blob = path.read_bytes()
    except (FileNotFoundError, NotADirectoryError):  # not made yet (or no folder): trace
        return None
    except OSError as exc:
        log.warning("cannot read the traced plant program %s (%s): tracing it again", path, exc)
        return None
    try:
        return export.deserialize(bytearray(blob))
    except Exception as exc:  # any damage to the file: flatbuffers and JAX raise many kinds
        log.warning("the traced plant program %s is unusable (%s: %s): removing it and "
                    "tracing again", path, type(exc).__name__, exc)
        with contextlib.suppress(OSError):  # a read-only folder: trace, as for a missing file
            path.unlink(missing_ok=True)
        return None


def _store(path: Path, exported: Any) -> None:
    """Write ``exported`` to ``path`` atomically (a reader sees the whole file or none)."""
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_bytes(exported.serialize())
        os.replace(tmp, path)
    except OSError as exc:
        log.warning("cannot keep the traced plant program in %s (%s): the next run traces "
                    "it again", path.parent, exc)
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)


def cached_jit(name: str, fn: Callable[..., Any], params: Any,
               example_args: Sequence[Any],
               compiler_options: Mapping[str, str] | None = None) -> Callable[..., Any]:
    """``jax.jit(fn)``, its tracing kept on disk when :func:`use_cache` set a folder.

    ``fn`` must depend on nothing but ``params`` (baked in as constants) and its
    arguments, which every call passes with the shapes and dtypes of ``example_args``
    (arrays or ``jax.ShapeDtypeStruct``). ``compiler_options`` (XLA debug options by
    name) apply when the program is compiled, from the trace or from the kept file
    alike: they are not part of the trace, so not of its key.
    """
    options = dict(compiler_options) if compiler_options else None
    jitted = jax.jit(fn, compiler_options=options)
    if _cache_dir is None:
        return jitted
    try:  # jax.export's (de)serialization needs it; JAX itself does not
        import flatbuffers  # noqa: F401
    except ImportError:
        log.warning("the flatbuffers package is not installed (pip install flatbuffers): "
                    "the traced plant program is not kept, every run traces it")
        return jitted
    from jax import export

    try:
        key = program_key(name, params, example_args)
    except TypeError as exc:
        log.warning("%s: not cached", exc)
        return jitted
    path = _cache_dir / f"{name}-{key[:32]}{SUFFIX}"
    exported = _load(path)
    if exported is None:
        exported = export.export(jitted)(*example_args)
        _store(path, exported)
        log.debug("traced the plant program %s and kept it in %s", name, path)
    return jax.jit(exported.call, compiler_options=options)
