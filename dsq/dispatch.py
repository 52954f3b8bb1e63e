"""One code path on every x86-64 processor: cap the SIMD dispatch of numpy and torch at AVX2.

numpy, torch, oneDNN and MKL pick their kernels at run time from the CPU's features. On a CPU
with AVX-512 they take other code paths than on one without: numpy's float64 ``sin``, ``cos``,
``exp`` and ``log`` switch from the C library to SVML kernels that differ in the last bits,
and torch's vectorised kernels change width. Those bits move ray-cast silhouettes, sample
points and trial outcomes, so the same params would give other data on another machine.

:func:`pin_cpu_dispatch` sets, as defaults of the environment (a value the user set wins):

- ``NPY_DISABLE_CPU_FEATURES``: numpy's AVX-512 groups off, so float64 transcendentals come
  from the C library, as on an AVX2 machine;
- ``ATEN_CPU_CAPABILITY=avx2``, ``ONEDNN_MAX_CPU_ISA=AVX2``, ``MKL_CBWR=AVX2``: torch's,
  oneDNN's and MKL's kernels at the AVX2 level (set only on a CPU that has AVX2).

It must run before numpy and torch are imported; ``import dsq`` runs it, so every stage, the
command line and the worker processes (which inherit the environment) get it.
``DSQ_NATIVE_DISPATCH=1`` leaves the dispatch alone (faster on AVX-512, not reproducible
across processors). The thread counts are fixed where the work runs (``threads`` params).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import MutableMapping

__all__ = ["PINNED_DISPATCH", "pin_cpu_dispatch"]

#: The settings, by environment variable. The first holds on any x86-64 CPU; the others need AVX2.
PINNED_DISPATCH: dict[str, str] = {
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
    "ATEN_CPU_CAPABILITY": "avx2",
    "ONEDNN_MAX_CPU_ISA": "AVX2",
    "MKL_CBWR": "AVX2",
}
_NEEDS_AVX2 = ("ATEN_CPU_CAPABILITY", "ONEDNN_MAX_CPU_ISA", "MKL_CBWR")


def _has_avx2(cpuinfo: Path = Path("/proc/cpuinfo")) -> bool:
    try:
        for line in cpuinfo.read_text().splitlines():
            if line.startswith("flags"):
                return "avx2" in line.split(":", 1)[1].split()
    except OSError:
        pass
    return False


def pin_cpu_dispatch(environ: MutableMapping[str, str] | None = None, has_avx2: bool | None = None) -> dict[str, str]:
    """Set :data:`PINNED_DISPATCH` as defaults of ``environ`` (default ``os.environ``); returns
    what it set. Nothing on a non-x86 machine, or when ``DSQ_NATIVE_DISPATCH=1``."""
    environ = os.environ if environ is None else environ
    if environ.get("DSQ_NATIVE_DISPATCH") == "1" or not _is_x86_64():
        return {}
    avx2 = _has_avx2() if has_avx2 is None else has_avx2
    applied = {}
    for name, value in PINNED_DISPATCH.items():
        if name in environ or (name in _NEEDS_AVX2 and not avx2):
            continue
        environ[name] = value
        applied[name] = value
    return applied


def _is_x86_64() -> bool:
    import platform

    return platform.machine().lower() in ("x86_64", "amd64") and sys.platform.startswith("linux")
