"""Build and load nerftwin's C kernels: compiled once per source with the system's C compiler, kept in the cache.

A kernel is a C file beside the module that calls it. ``load(source)`` compiles it
(``cc -O3 -march=native -shared -fPIC``) into ``cache_dir()/native/<name>-<hash of source, flags and CPU>.so``
the first time, atomically (processes that build it at once each write their own file and rename it into
place), and opens it with ctypes. Without a compiler, when compiling fails, or with ``NERFTWIN_NATIVE=0`` it
returns None and says why in ``unavailable_reason``: callers then take their PyTorch path, which is also the
kernels' reference in the tests.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
from pathlib import Path

from nerftwin.resources import cache_dir

NATIVE_ENV = "NERFTWIN_NATIVE"
"""Set to 0 to use the PyTorch paths instead of the C kernels."""
FLAGS = ("-O3", "-std=c11", "-shared", "-fPIC", "-pthread")
TUNED = ("-march=native",)
"""Tried first (with the library's name keyed to this CPU): 25–30 % faster on the grid kernel; dropped where
the compiler refuses it."""
_loaded: dict[str, ctypes.CDLL | None] = {}
_reasons: dict[str, str] = {}


def enabled() -> bool:
    """False where ``NERFTWIN_NATIVE`` is 0, off, false or no."""
    return os.environ.get(NATIVE_ENV, "1").strip().lower() not in ("0", "off", "false", "no")


def compiler() -> str | None:
    """The C compiler to use: ``$CC``, else cc, gcc or clang on the PATH; None without one."""
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def library_path(source: Path) -> Path:
    """Where the shared library of the C file ``source`` is kept: its name carries a hash of the source, the
    flags and this CPU (a cache shared by machines of other CPUs builds their own)."""
    key = Path(source).read_bytes() + " ".join(FLAGS + TUNED).encode() + _cpu().encode()
    return cache_dir() / "native" / f"{Path(source).stem}-{hashlib.sha256(key).hexdigest()[:16]}.so"


def _cpu() -> str:
    """The machine, the CPU's model and its instruction-set flags (Linux), as far as they can be read."""
    text = platform.machine() + " " + platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(("model name", "flags", "Features")):
                text += "\n" + line
                if line.startswith(("flags", "Features")):
                    break
    except OSError:
        pass
    return text


def load(source: Path) -> ctypes.CDLL | None:
    """The C file ``source`` compiled where needed and opened with ctypes; None where it cannot be
    (``unavailable_reason(source)`` says why) or ``NERFTWIN_NATIVE`` is 0."""
    name = str(source)
    if not enabled():
        _reasons[name] = f"{NATIVE_ENV}={os.environ.get(NATIVE_ENV)}"
        return None
    if name in _loaded:
        return _loaded[name]
    library = None
    try:
        path = library_path(source)
        if not path.exists():
            _build(Path(source), path)
        library = ctypes.CDLL(str(path))
    except (OSError, RuntimeError, subprocess.SubprocessError) as error:
        _reasons[name] = str(error)
    _loaded[name] = library
    return library


def unavailable_reason(source: Path) -> str:
    """Why ``load(source)`` returned None ("" when it has not, or has not been asked)."""
    return _reasons.get(str(source), "")


def _build(source: Path, path: Path) -> None:
    cc = compiler()
    if cc is None:
        raise RuntimeError("no C compiler (cc, gcc or clang) on the PATH")
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(suffix=".so", dir=path.parent)
    os.close(handle)
    try:
        for flags in (FLAGS + TUNED, FLAGS):
            command = [cc, *flags, str(source), "-o", temporary, "-lm"]
            result = subprocess.run(command, capture_output=True, text=True, timeout=300)
            if result.returncode == 0:
                break
        if result.returncode != 0:
            raise RuntimeError(f"compiling {source.name} failed: {result.stderr.strip()[-2000:]}")
        os.replace(temporary, path)
    finally:
        if os.path.exists(temporary):
            os.unlink(temporary)
