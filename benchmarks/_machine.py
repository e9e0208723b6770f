"""Where a benchmark ran, for its JSON summary: ``"machine": machine()``.

CPU model (vendor, family/model), cores (and threads a core, a cgroup's CPU quota), AVX-512, L2
cache size, the cap on oneDNN's instruction set,
JAX version and devices, and any NVIDIA GPU.
Read from /proc/cpuinfo and /sys (Linux), JAX and ``nvidia-smi -L``; what cannot be read is
None. Call it after the benchmark has set its XLA flags: it starts JAX's backends.
"""

from __future__ import annotations

import os
import pathlib
import shutil
import subprocess


def _cpuinfo() -> dict[str, str]:
    """The first processor's fields of /proc/cpuinfo ({} where there is none)."""
    fields: dict[str, str] = {}
    try:
        text = pathlib.Path("/proc/cpuinfo").read_text()
    except OSError:
        return fields
    for line in text.splitlines():
        if not line.strip():
            if fields:
                break
            continue
        name, _, value = line.partition(":")
        fields.setdefault(name.strip(), value.strip())
    return fields


def _l2_cache() -> str | None:
    """cpu0's level-2 cache size as the kernel gives it (e.g. '2048K')."""
    for index in sorted(pathlib.Path("/sys/devices/system/cpu/cpu0/cache").glob("index*")):
        try:
            if (index / "level").read_text().strip() == "2":
                return (index / "size").read_text().strip()
        except OSError:
            return None
    return None


def _threads_per_core() -> int | None:
    """How many logical CPUs share cpu0's core (2 with SMT, hyper-threading)."""
    try:
        siblings = pathlib.Path("/sys/devices/system/cpu/cpu0/topology/thread_siblings_list").read_text().strip()
    except OSError:
        return None
    count = 0
    for part in siblings.split(","):
        low, _, high = part.partition("-")
        count += int(high) - int(low) + 1 if high else 1
    return count


def _cpu_quota() -> float | None:
    """The CPUs a cgroup (v2 ``cpu.max``, v1 ``cpu.cfs_quota_us``) lets this process use, None
    without a quota: a container may be limited below the CPUs its affinity shows."""
    try:
        quota, period = pathlib.Path("/sys/fs/cgroup/cpu.max").read_text().split()[:2]
        return None if quota == "max" else int(quota) / int(period)
    except (OSError, ValueError):
        pass
    try:
        quota = int(pathlib.Path("/sys/fs/cgroup/cpu/cpu.cfs_quota_us").read_text())
        period = int(pathlib.Path("/sys/fs/cgroup/cpu/cpu.cfs_period_us").read_text())
        return None if quota < 0 else quota / period
    except (OSError, ValueError):
        return None


def _gpus() -> list[str]:
    """NVIDIA GPUs as ``nvidia-smi -L`` names them (none without the tool)."""
    tool = shutil.which("nvidia-smi")
    if tool is None:
        return []
    try:
        out = subprocess.run([tool, "-L"], capture_output=True, text=True, timeout=20, check=False).stdout
    except (OSError, subprocess.SubprocessError):
        return []
    return [line.strip() for line in out.splitlines() if line.strip()]


def machine() -> dict:
    """The machine and JAX setup a benchmark ran on (JSON-serialisable)."""
    import jax

    from multiadvisor._xla import onednn_isa_cap
    from multiadvisor.experiments.provenance import onednn_isa

    info = _cpuinfo()
    flags = info.get("flags", "").split()
    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        usable = None
    devices = jax.devices()
    return {
        "cpu": info.get("model name") or info.get("Model") or None,
        "cpu_vendor": info.get("vendor_id"),
        "cpu_family_model": f"{info['cpu family']}/{info['model']}" if "cpu family" in info and "model" in info else None,
        "cpu_count": os.cpu_count(),
        "usable_cores": usable,  # logical CPUs this process may run on (its affinity)
        "threads_per_core": _threads_per_core(),
        "cgroup_cpu_quota": _cpu_quota(),
        "avx512": ("avx512f" in flags) if flags else None,
        "l2_cache": _l2_cache(),
        "onednn_max_cpu_isa": onednn_isa_cap(),  # as oneDNN reads it
        "onednn_isa": onednn_isa(),  # the level of oneDNN's float kernels (provenance.onednn_isa)
        "jax": jax.__version__,
        "jax_device_count": len(devices),  # XLA's devices: on a CPU, one per usable core by the package's flags
        "jax_devices": sorted({f"{d.platform}:{d.device_kind}" for d in devices}),
        "gpus": _gpus(),
    }


if __name__ == "__main__":
    import json

    print(json.dumps(machine()))
