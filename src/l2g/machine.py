"""The machine the numbers were measured on, as Table 5.3 and the timing records name it."""
from __future__ import annotations

import os
import platform
from pathlib import Path


def machine_description() -> str:
    """The CPU (its model name where Linux tells it), its core count and OS: times, and
    the last bits of every float, depend on it."""
    cpu = platform.processor() or platform.machine()
    try:
        names = [line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                 if line.startswith("model name")]
        cpu = names[0] if names else cpu
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} CPU cores, {platform.system()} (CPU only)"
