"""What the benchmarks say about the machine they ran on (imported by the scripts beside it)."""

from __future__ import annotations

import os
import platform
from pathlib import Path


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo (else what ``platform`` says)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def describe(how: str = "") -> str:
    """"x86_64, <model>, 2 CPUs" (+ ``how`` the script ran, e.g. "one process")."""
    text = f"{platform.machine()}, {cpu_model()}, {os.cpu_count()} CPUs"
    return f"{text}{', ' + how if how else ''}"
