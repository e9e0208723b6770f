"""XLA settings applied before JAX creates its CPU client.

- XLA's CPU backend (jaxlib 0.10) hands small fusions to the YNNPACK library by default;
  for this project's many tiny gathers, scatters and reductions that costs about 3x in
  tabular throughput (docs/performance.md has the measurement). Library fusions are
  turned off unless the user set ``xla_cpu_experimental_ynn_fusion_type`` themselves.
- One XLA CPU device per usable core (``xla_force_host_platform_device_count``, unless the
  user set a count), so that a batch of agents can be split over the cores
  (``Trainer.run_chunk_batch``): on one device XLA splits each of the fused loop's many
  small operations over the threads, which gains little; two devices with half the agents
  each ran 1.7-1.8x one device with all of them (docs/performance.md, "One device per
  core"). Other JAX code sees the extra devices and still runs on the first by default.

``MULTIADVISOR_KEEP_XLA_FLAGS=1`` leaves XLA_FLAGS untouched.
"""

from __future__ import annotations

import os

YNN_FLAG = "--xla_cpu_experimental_ynn_fusion_type="
DEVICE_COUNT_FLAG = "--xla_force_host_platform_device_count="


def usable_cores() -> int:
    """Cores this process may run on (its affinity mask where the platform has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


_USER_FLAGS = os.environ.get("XLA_FLAGS")  # as the user set them: read before configure_xla_flags


def user_xla_flags() -> str | None:
    """XLA_FLAGS as they were before this package added its own (None: unset). Other
    machines (Ray workers) get these, and add their own device count."""
    return _USER_FLAGS


def configure_xla_flags() -> None:
    if os.environ.get("MULTIADVISOR_KEEP_XLA_FLAGS") == "1":
        return
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_cpu_experimental_ynn_fusion_type" not in flags:
        flags = flags + " " + YNN_FLAG
    if "xla_force_host_platform_device_count" not in flags:
        flags = flags + f" {DEVICE_COUNT_FLAG}{usable_cores()}"
    os.environ["XLA_FLAGS"] = flags.strip()


def configure_compilation_cache() -> None:
    """Keeps compiled programs on disk so a second run of a command does not recompile.

    The folder is ``$MULTIADVISOR_JAX_CACHE`` (empty: no cache), by default
    ``~/.cache/multiadvisor/jax``; a ``JAX_COMPILATION_CACHE_DIR`` set by the user wins.
    """
    if "JAX_COMPILATION_CACHE_DIR" in os.environ:
        return
    folder = os.environ.get("MULTIADVISOR_JAX_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "multiadvisor", "jax"))
    if not folder:
        return
    os.environ["JAX_COMPILATION_CACHE_DIR"] = folder
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "1")
    import sys

    if "jax" in sys.modules:  # imported before us: its config has read the environment already
        import jax

        jax.config.update("jax_compilation_cache_dir", folder)
        jax.config.update(
            "jax_persistent_cache_min_compile_time_secs", float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"])
        )


def unroll_threefry_on_cpu() -> None:
    """Lowers JAX's threefry PRNG on the CPU with its 20 rounds unrolled, as JAX does on other
    platforms, instead of a 5-step loop: the same bits (a test compares them), XLA fuses the
    rounds, and the 2 048 batch indices of a tabular step cost 2-3 us instead of 10
    (docs/performance.md). Uses JAX internals; if they moved, nothing changes. Skipped with
    ``MULTIADVISOR_KEEP_XLA_FLAGS=1``."""
    if os.environ.get("MULTIADVISOR_KEEP_XLA_FLAGS") == "1":
        return
    try:
        from jax._src.interpreters import mlir
        from jax._src.random import threefry2x32 as threefry

        mlir.register_lowering(threefry.threefry2x32_p, threefry._threefry2x32_lowering_rule, platform="cpu")
    except (ImportError, AttributeError):  # another JAX: its own lowering stays
        pass
