"""The XLA settings of multiadvisor's fast paths, applied only where asked for.

Importing the package leaves ``XLA_FLAGS`` alone. The processes multiadvisor owns set them
before JAX starts: the command line (``cli.main``), the benchmarks, the test suite
(``tests/conftest.py``) and Ray workers (``MULTIADVISOR_USE_ALL_CORES=1`` in their
environment). A library user opts in with ``multiadvisor.use_all_cores()`` before JAX starts
its backends (or ``MULTIADVISOR_USE_ALL_CORES=1`` in the environment before the import).
The settings:

- One XLA CPU device per usable core (``xla_force_host_platform_device_count``, unless the
  user set a count), so that a batch of agents can be split over the cores
  (``Trainer.run_chunk_batch``): on one device XLA splits each of the fused loop's many
  small operations over the threads, which gains little; two devices with half the agents
  each ran 1.7-1.8x one device with all of them (docs/performance.md, "One device per
  core"). Other JAX code in the process sees the extra devices and still runs on the first
  by default.
- Library fusions off: XLA's CPU backend (jaxlib 0.10) hands small fusions to the YNNPACK
  library by default; for this project's many tiny gathers, scatters and reductions that
  costs about 3x in tabular throughput (docs/performance.md). Left as the user set it when
  ``xla_cpu_experimental_ynn_fusion_type`` is already in XLA_FLAGS.
- oneDNN capped at AVX2 (``ONEDNN_MAX_CPU_ISA=AVX2``, on x86-64 only, unless the user set
  ``ONEDNN_MAX_CPU_ISA`` or ``DNNL_MAX_CPU_ISA``): with the library fusions off, XLA's CPU
  matrix products run in oneDNN's kernels, which oneDNN picks by the instruction set of the
  CPU it finds, and its AVX2 and AVX-512 kernels round differently. Capped, an AVX-512 CPU
  runs the AVX2 kernels: an AMD EPYC Zen 5 gives an AMD EPYC Zen 2's neural rows, bit for
  bit (docs/results-store.md, "Numbers across CPUs"). What it costs on an AVX-512
  CPU: docs/performance.md, "oneDNN's level"; ``ONEDNN_MAX_CPU_ISA=ALL`` lifts it.

``MULTIADVISOR_KEEP_XLA_FLAGS=1`` leaves XLA_FLAGS and oneDNN's cap untouched everywhere, the
opt-in included.
"""

from __future__ import annotations

import os
import sys

YNN_FLAG = "--xla_cpu_experimental_ynn_fusion_type="
DEVICE_COUNT_FLAG = "--xla_force_host_platform_device_count="
OPT_IN_ENV = "MULTIADVISOR_USE_ALL_CORES"
#: oneDNN's cap on the instruction set it uses (its older name second); read at its first use
ONEDNN_ISA_ENV = ("ONEDNN_MAX_CPU_ISA", "DNNL_MAX_CPU_ISA")
PORTABLE_ONEDNN_ISA = "AVX2"
X86_64_MACHINES = ("x86_64", "amd64")  # platform.machine(), lower-cased, of the CPUs oneDNN is capped on


def usable_cores() -> int:
    """Cores this process may run on (its affinity mask where the platform has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


#: what configure_xla_flags set and the user's flags before it, for child processes
_INHERITED_OURS, _INHERITED_USER = "MULTIADVISOR_XLA_FLAGS_SET", "MULTIADVISOR_XLA_FLAGS_USER"
_APPLIED: dict[str, str | None] = {}  # once configure_xla_flags ran: "user" -> XLA_FLAGS before it, "ours" -> after


def user_xla_flags() -> str | None:
    """XLA_FLAGS as the user set them, without what this package added (None: unset). Ray
    workers get these, and add their own device count."""
    if _APPLIED and os.environ.get("XLA_FLAGS") == _APPLIED["ours"]:
        return _APPLIED["user"]
    return os.environ.get("XLA_FLAGS")


def with_package_flags(flags: str, cores: int) -> str:
    """``flags`` with the library fusions off and ``cores`` CPU devices, each unless set already."""
    if "xla_cpu_experimental_ynn_fusion_type" not in flags:
        flags = flags + " " + YNN_FLAG
    if "xla_force_host_platform_device_count" not in flags:
        flags = flags + f" {DEVICE_COUNT_FLAG}{cores}"
    return flags.strip()


def onednn_isa_cap() -> str | None:
    """The cap on oneDNN's instruction set in this process's environment, upper-cased as
    oneDNN reads it (and, as it does, not trimmed); None for none."""
    value = next((os.environ[name] for name in ONEDNN_ISA_ENV if os.environ.get(name)), None)
    return value.upper() if value else None


def cap_onednn_isa() -> None:
    """Caps oneDNN at ``PORTABLE_ONEDNN_ISA`` on x86-64, unless a cap is set already."""
    import platform

    if platform.machine().lower() in X86_64_MACHINES and onednn_isa_cap() is None:
        os.environ[ONEDNN_ISA_ENV[0]] = PORTABLE_ONEDNN_ISA


def backends_started() -> bool:
    """Whether JAX has created its backends (from then on XLA_FLAGS are read no more)."""
    if "jax" not in sys.modules:
        return False
    try:
        from jax._src import xla_bridge

        return bool(xla_bridge.backends_are_initialized())
    except (ImportError, AttributeError):  # another JAX: assume started, the safe answer
        return True


def configure_xla_flags() -> bool:
    """Adds the package's flags to XLA_FLAGS (for the processes multiadvisor owns; library
    users call ``use_all_cores``). Returns whether they take effect: False under
    ``MULTIADVISOR_KEEP_XLA_FLAGS=1`` or once JAX's backends exist (nothing is changed then)."""
    if os.environ.get("MULTIADVISOR_KEEP_XLA_FLAGS") == "1" or backends_started():
        return False
    user = os.environ.get("XLA_FLAGS")
    if _APPLIED and user == _APPLIED["ours"]:
        return True
    if user is not None and user == os.environ.get(_INHERITED_OURS):
        # set by a parent multiadvisor process (a test worker, a subprocess): the user's
        # flags are the parent's user's, not the parent's whole setting
        user = os.environ.get(_INHERITED_USER) or None
    ours = with_package_flags(user or "", usable_cores())
    cap_onednn_isa()
    os.environ["XLA_FLAGS"] = ours
    os.environ[_INHERITED_OURS], os.environ[_INHERITED_USER] = ours, user or ""
    _APPLIED.update(user=user, ours=ours)
    return True


def use_all_cores() -> None:
    """Opts this process in to the settings of multiadvisor's own processes: one XLA CPU
    device per usable core, so that ``Trainer.train_batch`` and ``run_chunk_batch`` split a
    batch of agents over the cores, XLA's library fusions off (both measured in
    docs/performance.md), and oneDNN capped at AVX2, so that an AVX-512 CPU computes with
    the kernels of an AVX2 one (docs/results-store.md, "Numbers across CPUs"). Call it before the first JAX computation (``jax.devices()``
    included): RuntimeError if JAX's backends exist already, unless it ran before they
    started. Other JAX code in the process sees the extra CPU devices and still runs on the
    first by default. Does nothing under ``MULTIADVISOR_KEEP_XLA_FLAGS=1``."""
    if os.environ.get("MULTIADVISOR_KEEP_XLA_FLAGS") == "1":
        return
    if _APPLIED and os.environ.get("XLA_FLAGS") == _APPLIED["ours"]:
        return  # applied before JAX started: in effect
    if backends_started():
        import jax

        raise RuntimeError(
            "multiadvisor.use_all_cores() must run before JAX starts its backends, but JAX is "
            f"running already with {jax.local_device_count()} {jax.default_backend()} device(s): call it "
            "right after `import multiadvisor`, before any JAX computation, or start Python with "
            f"{OPT_IN_ENV}=1 (or set XLA_FLAGS=--xla_force_host_platform_device_count=N yourself)"
        )
    configure_xla_flags()


def apply_opt_in_from_environment() -> None:
    """``MULTIADVISOR_USE_ALL_CORES=1``: ``use_all_cores()`` at import (how Ray workers get it)."""
    value = os.environ.get(OPT_IN_ENV)
    if value in (None, "", "0"):
        return
    if value != "1":
        raise ValueError(f"{OPT_IN_ENV} must be 1 (or 0/unset), got {value!r}")
    if not configure_xla_flags() and os.environ.get("MULTIADVISOR_KEEP_XLA_FLAGS") != "1":
        import warnings

        warnings.warn(f"{OPT_IN_ENV}=1, but JAX was running before multiadvisor was imported: XLA_FLAGS "
                      "are left as they were", RuntimeWarning, stacklevel=2)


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
