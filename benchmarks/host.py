"""The machine a measurement ran on, without JAX or jaxddpg: the CPU and the widest vector
ISA XLA:CPU compiles for. ``benchmarks.common`` adds JAX's side; the scripts that run in
another venv (``benchmarks.rejax_pendulum``) use it alone."""
from __future__ import annotations

import os
import platform
from datetime import datetime, timezone
from pathlib import Path


def cpu() -> str:
    """The CPU's model name (from /proc/cpuinfo where there is one)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def isa() -> str:
    """The widest vector ISA XLA:CPU compiles for here: the CPU's (AVX-512, AVX2, ...), or the
    lower one that ``XLA_FLAGS=--xla_cpu_max_isa=...`` asks for."""
    own, asked = _isas()
    return f"{own}, XLA limited to {asked}" if asked else own


def compiled_for() -> str:
    """The ISA XLA compiles for, as a file-name word: the cap in XLA_FLAGS, else the CPU's
    (avx512, avx2, ...)."""
    own, asked = _isas()
    return (asked or own).lower().replace("-", "")


def _isas() -> tuple[str, str | None]:
    """(the CPU's widest vector ISA, the cap XLA_FLAGS asks for or None)."""
    try:
        flags = set(next(line for line in Path("/proc/cpuinfo").read_text().splitlines() if line.startswith("flags")).split())
    except (OSError, StopIteration):
        flags = set()
    own = next((name for flag, name in (("avx512f", "AVX-512"), ("avx2", "AVX2"), ("avx", "AVX"), ("sse4_2", "SSE4.2"))
                if flag in flags), platform.machine())
    asked = next((f.split("=", 1)[1] for f in os.environ.get("XLA_FLAGS", "").split() if f.startswith("--xla_cpu_max_isa=")), None)
    return own, asked


def describe() -> dict:
    """CPU, ISA, cores, Python and today's date (UTC)."""
    return {"cpu": cpu(), "isa": isa(), "cores": os.cpu_count(), "python": platform.python_version(),
            "date": datetime.now(timezone.utc).strftime("%Y-%m-%d")}
