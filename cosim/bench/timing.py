"""Timing helpers of the benchmark: medians of repeats, per-call times, the machine."""

from __future__ import annotations

import os
import platform
import statistics
import subprocess
import time
from pathlib import Path

__all__ = ["cpu_mhz", "machine", "median", "run_tool", "time_per_call", "timed"]


def median(values) -> float:
    return float(statistics.median(values))


def time_per_call(run, n: int, repeats: int) -> float:
    """Median over ``repeats`` of the time of ``run(n)`` divided by ``n``, ns."""
    run(min(n, 10))  # warm-up: imports, caches, first-call costs
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        run(n)
        times.append((time.perf_counter_ns() - t0) / n)
    return median(times)


def timed(fn, repeats: int) -> tuple[float, object]:
    """Median wall time (s) of ``fn()`` over ``repeats`` and the last result."""
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return median(times), out


def cpu_mhz() -> float | None:
    """Nominal clock from /proc/cpuinfo (MHz), if any."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("cpu MHz"):
                    return float(line.split(":")[1])
    except OSError:
        pass
    return None


def machine() -> dict:
    """What the numbers were measured on: lscpu's model name, CPUs, clock, OS, Python."""
    model = platform.processor() or "unknown"
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=10).stdout
        info = dict(line.split(":", 1) for line in out.splitlines() if ":" in line)
        info = {k.strip(): v.strip() for k, v in info.items()}
        model = info.get("Model name", model)
        hyper = info.get("Hypervisor vendor")
    except (OSError, subprocess.SubprocessError):
        hyper = None
    return {"cpu_model": model, "cpus": os.cpu_count(), "cpu_mhz": cpu_mhz(), "hypervisor": hyper,
            "os": f"{platform.system()} {platform.release()}", "python": platform.python_version(),
            "compiler": _cc_version()}


def _cc_version() -> str:
    try:
        return subprocess.run(["cc", "--version"], capture_output=True, text=True, timeout=10).stdout.splitlines()[0]
    except (OSError, subprocess.SubprocessError, IndexError):
        return "unknown"


def run_tool(cmd: list) -> str:
    """Run a compiler or harness (argument list, no shell); its stdout, or RuntimeError with its stderr."""
    proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{Path(str(cmd[0])).name} failed ({proc.returncode}): {proc.stderr.strip()[-2000:]}")
    return proc.stdout
