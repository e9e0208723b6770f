"""Provenance of a run: what computed its numbers, recorded with it in the results store.

``current()`` describes this process: the versions of Python, JAX, jaxlib and NumPy, JAX's
platform, the device (the GPU's name, or the CPU's model), the device count, the XLA flags
that can change numbers and the settings that do (JAX's, the CPU's family and model, the
neural backend's fixed shape). Its ``NUMERICS_FIELDS`` decide
whether two runs' numbers are comparable bit for bit (docs/results-store.md, "Provenance"):

- jax, jaxlib: the compiler and its lowerings; numpy: it draws the study plans (pool,
  targets, advisor subsets), and NumPy keeps a Generator's draws fixed only within a version;
- platform and device: XLA compiles for the device it runs on (a CPU's instruction set
  included), so another GPU or CPU model may round differently;
- XLA flags, except the host device count (tabular numbers do not depend on the device
  split, tested bit for bit; a neural batch's split is part of its fixed shape, below) and
  dump options (they only write files);
- JAX settings: 64-bit mode, default matmul precision, the PRNG and its partitionable mode,
  the dtype promotion;
- on a CPU its vendor, family and model (``cpu_family_model``, with the JAX settings): the
  device's name does not tell two CPUs sold under one name apart;
- for neural runs on a CPU, the instruction set of oneDNN's float kernels (``onednn_isa``,
  with the JAX settings; ``onednn_isa()`` says how it is read): XLA's matrix products run in
  them, and their AVX2 and AVX-512 kernels round differently (docs/results-store.md,
  "Numbers across CPUs"). A neural CPU run recorded without it counts as ``AVX2`` on an AMD
  family 23 CPU (``LEGACY_AVX2_CPUS``: no AVX-512), else as ``unrecorded``, equal to no
  level. Tables do not record it: the paper's study gives the same rows with either kernels;
- the neural backend's fixed shape (``neural_shape``, devices x vmap width, recorded with the
  JAX settings): a batched neural run's float roundings follow it. Runs whose numbers do not
  depend on it (tables, one agent alone) do not record it (``for_runs``), and a setting only
  one of two provenances holds is not compared.

Python's version and the device count are recorded but not compared (a neural batch's
device count is compared as part of its fixed shape). A run recorded before
provenance existed has none ("unknown"): it is compatible with any other and is reported.
"""

from __future__ import annotations

import functools
import os
import platform as _platform
import shlex
import subprocess
from typing import Any, Iterable, Mapping

from .store import PROVENANCE_FIELDS

NUMERICS_FIELDS = ("jax", "jaxlib", "numpy", "platform", "device", "xla_flags", "jax_config_json")
#: XLA flags (by name) that change no number
NON_NUMERICS_FLAGS = ("xla_force_host_platform_device_count",)
NON_NUMERICS_FLAG_PREFIXES = ("xla_dump",)
#: JAX settings that change numbers
JAX_SETTINGS = ("jax_enable_x64", "jax_default_matmul_precision", "jax_default_prng_impl",
                "jax_threefry_partitionable", "jax_numpy_dtype_promotion")
UNKNOWN = "unknown"


SHAPE_SETTING = "neural_shape"
CPU_SETTING = "cpu_family_model"
ISA_SETTING = "onednn_isa"
NATIVE_ISA = "native"
UNRECORDED_ISA = "unrecorded"  # a neural CPU run recorded before ISA_SETTING, on another CPU
#: the levels of oneDNN's float kernels recorded by name, with the /proc/cpuinfo flags a CPU
#: needs for them (XLA's own code needs AVX2 and FMA to compute as at AVX-512)
ISA_LEVELS = {
    "AVX2": frozenset({"avx2", "fma"}),
    "AVX512_CORE": frozenset({"avx2", "fma", "avx512f", "avx512bw", "avx512vl", "avx512dq"}),
}
#: caps that leave an AVX-512 CPU at its AVX-512 float kernels (oneDNN's values above
#: AVX512_CORE add integer and half-precision instructions)
_AVX512_CAPS = ("ALL", "AVX512_CORE", "AVX512_CORE_VNNI", "AVX512_CORE_BF16", "AVX512_CORE_FP16",
                "AVX512_CORE_AMX", "AVX512_CORE_AMX_FP16", "AVX10_1_512", "AVX10_1_512_AMX",
                "AVX10_1_512_AMX_FP16", "AVX10_2_512", "AVX10_2_512_AMX_2")
#: CPU families without AVX-512 (``cpu_family_model`` prefixes): a neural run recorded there
#: before ``ISA_SETTING`` ran oneDNN's AVX2 kernels
LEGACY_AVX2_CPUS = ("AuthenticAMD family 23 ",)  # Zen, Zen+ and Zen 2


def current() -> dict[str, Any]:
    """This process's provenance (PROVENANCE_FIELDS); starts JAX's backend. The neural fixed
    shape (``SHAPE_SETTING``) is read on each call: its settings are environment variables."""
    from multiadvisor.learner.train import default_devices, default_group, fixed_width

    here = _process()
    try:
        shape = {SHAPE_SETTING: f"{default_devices()}x{fixed_width(default_group(fixed_shape=True))}"}
    except ValueError:  # settings no batch could run with: no batched run records them
        shape = {}
    return {**here, "jax_config_json": {**here["jax_config_json"], **shape}}


def for_runs(provenance: Mapping[str, Any], fixed_shape: bool, neural: bool) -> dict[str, Any]:
    """``provenance`` as recorded for runs computed at the neural backend's fixed shape
    (``Trainer.fixed_shape`` of a batch), or without ``SHAPE_SETTING`` for runs whose numbers
    do not depend on it (tabular batches: tested bit for bit; one agent trained alone); and
    without ``ISA_SETTING`` for tabular runs (``neural`` False)."""
    settings = dict(provenance["jax_config_json"])
    if not fixed_shape:
        settings.pop(SHAPE_SETTING, None)
    if not neural:
        settings.pop(ISA_SETTING, None)
    return {**provenance, "jax_config_json": settings}


def carry_numerics(fixed_shape: bool, neural: bool) -> dict[str, Any]:
    """What in this process changes a fused run's float roundings, flat (the settings beside
    the versions), for a resume state's fingerprint (``learner.resume.NUMERICS_KEY``): a
    state is continued only by a process that computes as the one that saved it. NumPy is
    left out: it draws study plans, not a run's numbers."""
    here = for_runs(current(), fixed_shape, neural)
    return {**{k: here[k] for k in NUMERICS_FIELDS if k not in ("numpy", "jax_config_json")},
            **here["jax_config_json"]}


@functools.lru_cache(maxsize=1)
def _process() -> dict[str, Any]:
    """What ``current`` does not read afresh, computed once."""
    import jax
    import jaxlib
    import numpy as np

    devices = jax.devices()
    backend = devices[0].platform
    return {
        "python": _platform.python_version(),
        "jax": jax.__version__,
        "jaxlib": getattr(jaxlib, "__version__", None) or _jaxlib_version(),
        "numpy": np.__version__,
        "platform": backend,
        "device": cpu_model() if backend == "cpu" else str(devices[0].device_kind),
        "device_count": len(devices),
        "xla_flags": numerics_flags(os.environ.get("XLA_FLAGS", "")),
        "jax_config_json": {**{name: _setting(jax, name) for name in JAX_SETTINGS},
                            **({CPU_SETTING: cpu_family_model(), ISA_SETTING: onednn_isa()}
                               if backend == "cpu" else {})},
    }


def _jaxlib_version() -> str:
    from jaxlib import version

    return version.__version__


def _setting(jax, name: str) -> Any:
    try:
        value = getattr(jax.config, name)
    except AttributeError:  # a JAX without this setting
        return None
    return value if value is None or isinstance(value, (bool, int, float, str)) else str(value)


def numerics_flags(xla_flags: str) -> str:
    """The XLA flags that can change numbers, as ``--name=value`` sorted by name (the last
    of a repeated flag wins, as in XLA); '' for none."""
    try:
        tokens = shlex.split(xla_flags)
    except ValueError:  # unbalanced quotes: XLA splits on blanks
        tokens = xla_flags.split()
    flags: dict[str, str | None] = {}
    for token in tokens:
        name, eq, value = token.lstrip("-").partition("=")
        if name in NON_NUMERICS_FLAGS or name.startswith(NON_NUMERICS_FLAG_PREFIXES):
            continue
        flags[name] = value if eq else None
    return " ".join(f"--{n}" if v is None else f"--{n}={v}" for n, v in sorted(flags.items()))


def _cpuinfo() -> dict[str, str]:
    """Each field of /proc/cpuinfo at its first appearance (the first processor's), in file
    order; {} where there is none."""
    fields: dict[str, str] = {}
    try:
        with open("/proc/cpuinfo") as handle:
            for line in handle:
                key, sep, value = line.partition(":")
                if sep:
                    fields.setdefault(key.strip(), value.strip())
    except OSError:
        pass
    return fields


def cpu_model() -> str:
    """The CPU's model name (Linux: /proc/cpuinfo, else lscpu) and the machine architecture."""
    name = next((v for k, v in _cpuinfo().items() if k in ("model name", "Model", "Hardware", "cpu model")), "")
    if not name:
        try:
            out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=5).stdout
            name = next((line.split(":", 1)[1].strip() for line in out.splitlines()
                         if line.startswith("Model name")), "")
        except (OSError, subprocess.SubprocessError):
            pass
    name = name or _platform.processor() or "unknown CPU"
    return f"{name} ({_platform.machine()})" if _platform.machine() else name


def cpu_family_model() -> str:
    """The CPU's vendor, family and model (Linux: /proc/cpuinfo; else the platform's
    processor string): the device's name covers several CPUs ("AMD EPYC": a Zen 2 without
    AVX-512, a Zen 5 with it)."""
    fields = _cpuinfo()
    if "cpu family" in fields and "model" in fields:
        return f"{fields.get('vendor_id', '?')} family {fields['cpu family']} model {fields['model']}"
    return _platform.processor() or _platform.machine() or "unknown"


def onednn_isa(cap: str | None = None, flags: Iterable[str] | None = None, machine: str | None = None,
               xla_flags: str | None = None) -> str:
    """The level of oneDNN's float kernels in this process, as recorded (``ISA_SETTING``):
    ``AVX2`` or ``AVX512_CORE``, the highest of ``ISA_LEVELS`` that the cap allows and the CPU
    has; any other cap as it is set (``SSE41``, ``AVX2_VNNI``, a misspelt one: never equal to a
    level above); ``NATIVE_ISA`` where XLA does not call oneDNN for its matrix products (its
    library fusions on: ``xla_cpu_experimental_ynn_fusion_type`` not set empty), on another
    architecture, or where oneDNN chooses on a CPU without AVX2 and FMA. Defaults: this
    process's cap (``_xla.onednn_isa_cap``: upper-cased and not trimmed, as oneDNN reads it),
    /proc/cpuinfo's flags, the platform's architecture, ``XLA_FLAGS``."""
    from multiadvisor._xla import X86_64_MACHINES, YNN_FLAG, onednn_isa_cap

    cap = onednn_isa_cap() if cap is None else (cap.upper() or None)
    machine = (_platform.machine() if machine is None else machine).lower()
    flags = set(_cpuinfo().get("flags", "").split() if flags is None else flags)
    xla_flags = os.environ.get("XLA_FLAGS", "") if xla_flags is None else xla_flags
    if machine not in X86_64_MACHINES or YNN_FLAG not in numerics_flags(xla_flags).split():
        return NATIVE_ISA
    if cap not in (None, "AVX2", *_AVX512_CAPS):
        return cap
    allowed = ("AVX2",) if cap == "AVX2" else ("AVX512_CORE", "AVX2")
    return next((level for level in allowed if ISA_LEVELS[level] <= flags), NATIVE_ISA)


# -- comparing -----------------------------------------------------------------------------------


def _hashable(value: Any) -> Any:
    return tuple(sorted(value.items())) if isinstance(value, dict) else value


def differences(recorded: Mapping[str, Any], here: Mapping[str, Any]) -> list[str]:
    """The numerics fields that differ, as 'field: recorded X, here Y'."""
    out = []
    for field in NUMERICS_FIELDS:
        a, b = recorded.get(field), here.get(field)
        if field == "jax_config_json" and isinstance(a, dict) and isinstance(b, dict):
            a, b = _with_level(recorded, a, b), _with_level(here, b, a)
        if _hashable(a) == _hashable(b):
            continue
        if isinstance(a, dict) and isinstance(b, dict):
            # a setting only one side holds was not recorded there: not compared
            changed = sorted(k for k in set(a) & set(b) if a[k] != b[k])
            if not changed:
                continue
            a = {k: a[k] for k in changed}
            b = {k: b[k] for k in changed}
        out.append(f"{'settings' if field == 'jax_config_json' else _label(field)}: recorded {a!r}, here {b!r}")
    return out


def _with_level(provenance: Mapping[str, Any], settings: dict, other: dict) -> dict:
    """``settings`` as compared with ``other``: a CPU run recorded before ``ISA_SETTING``,
    where the other holds it, at ``AVX2`` on a CPU without AVX-512 (``LEGACY_AVX2_CPUS``),
    else at ``UNRECORDED_ISA``, which no process records."""
    if ISA_SETTING in settings or ISA_SETTING not in other or provenance.get("platform") != "cpu":
        return settings
    cpu = str(settings.get(CPU_SETTING, ""))
    return {**settings, ISA_SETTING: "AVX2" if cpu.startswith(LEGACY_AVX2_CPUS) else UNRECORDED_ISA}


def _label(field: str) -> str:
    return {"xla_flags": "XLA flags", "jax_config_json": "JAX settings"}.get(field, field)


def mixing_error(what: str, recorded: Iterable[tuple[Mapping[str, Any], int]], here: Mapping[str, Any]) -> str | None:
    """None when every recorded provenance (with its run count) has the numerics of ``here``;
    else the message that refuses to mix them."""
    parts = []
    for prov, runs in recorded:
        diff = differences(prov, here)
        if diff:
            parts.append(f"{runs} run{'s' if runs != 1 else ''} recorded with other numerics ({'; '.join(diff)})")
    if not parts:
        return None
    if any(SHAPE_SETTING in part for part in parts):
        parts[-1] += (f" ({SHAPE_SETTING}: devices x vmap width of the neural backend's batches, set by "
                      "MULTIADVISOR_DEVICES and MULTIADVISOR_AGENT_GROUP, and on Ray by --num-cpus)")
    return (f"{what}: {', and '.join(parts)}; resuming here would mix two numerics in one study. "
            "Resume it where it was computed, use another results file, or pass --allow-mixed "
            "to record both (the report then marks the study mixed)")


# -- the report ----------------------------------------------------------------------------------


def summary(store, studies: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """The report's ``provenance`` key: each provenance with its runs per study, and per study
    whether its runs, or the advisors they were advised by, come from several numerics."""
    table = store.provenances()
    all_runs = {r["id"]: r for r in store.runs(status="done")}
    out_studies = []
    used: dict[int, int] = {}
    for row in studies:
        runs = [r for r in all_runs.values() if r["study_id"] == row["id"]]
        counts: dict[Any, int] = {}
        for run in runs:
            counts[run["provenance_id"]] = counts.get(run["provenance_id"], 0) + 1
            if run["provenance_id"] is not None:
                used[run["provenance_id"]] = used.get(run["provenance_id"], 0) + 1
        advisors = {a for r in runs for a in r["advisor_ids_json"]}
        ids = {r["provenance_id"] for r in runs} | {all_runs[a]["provenance_id"] for a in advisors if a in all_runs}
        known = [table[p] for p in sorted(ids, key=lambda p: (p is None, p or 0)) if p in table]
        mixed = any(differences(a, b) for k, a in enumerate(known) for b in known[k + 1:])
        out_studies.append({
            "id": row["id"], "name": row["name"], "profile": row["profile"], "family": row["family"],
            "seed": row["seed"], "mixed": mixed,
            "runs": {UNKNOWN if p is None else str(p): n for p, n in sorted(counts.items(), key=lambda kv: (kv[0] is None, kv[0] or 0))},
        })
    return {
        "numerics_fields": list(NUMERICS_FIELDS),
        "provenances": {str(p): {f: table[p][f] for f in PROVENANCE_FIELDS} for p in sorted(used)},
        "studies": out_studies,
        "mixed": any(s["mixed"] for s in out_studies),
    }


def header(data: Mapping[str, Any]) -> str:
    """One line for the report's head: how many provenances, and which studies are mixed."""
    mixed = [s["name"] for s in data["studies"] if s["mixed"]]
    unknown = sum(s["runs"].get(UNKNOWN, 0) for s in data["studies"])
    text = f"- Provenance: {len(data['provenances'])} recorded (section Provenance)"
    if unknown:
        text += f", {unknown:,} runs unknown"
    if mixed:
        text += f"; **mixed numerics** in {', '.join(mixed)}"
    return text


def markdown(data: Mapping[str, Any]) -> list[str]:
    """The report's "Provenance" section."""
    lines = ["## Provenance", ""]
    provs = data["provenances"]
    more = False
    if provs:
        more = any(not k.startswith("jax_") for p in provs.values() for k in p["jax_config_json"])
        level = any(ISA_SETTING in p["jax_config_json"] for p in provs.values())
        cpu = "the CPU and oneDNN's level" if level else "the CPU"
        settings_label = f"settings (JAX's; {cpu}; the neural fixed shape)" if more else "JAX settings"
        lines += [f"| provenance | Python | JAX | jaxlib | NumPy | platform | device | devices | XLA flags (numerics) | {settings_label} |",
                  "|---|---|---|---|---|---|---|---:|---|---|"]
        for key, p in provs.items():
            settings = ", ".join(f"{k.removeprefix('jax_')}={v}" for k, v in sorted(p["jax_config_json"].items()))
            lines.append(f"| {key} | {p['python']} | {p['jax']} | {p['jaxlib']} | {p['numpy']} | {p['platform']} | "
                         f"{p['device']} | {p['device_count']} | `{p['xla_flags'] or '(none)'}` | {settings} |")
        lines.append("")
    runs_of = []
    for s in data["studies"]:
        parts = ", ".join(f"{n} run{'s' if n != 1 else ''} of " + ("unknown provenance" if k == UNKNOWN else f"provenance {k}")
                          for k, n in s["runs"].items())
        mark = " **mixed**: its runs and advisors come from more than one numerics" if s["mixed"] else ""
        runs_of.append(f"- {s['name']} (profile `{s['profile']}`, family `{s['family']}`, seed {s['seed']}): "
                       f"{parts or 'no done runs'}{mark}")
    lines += runs_of
    if any(UNKNOWN in s["runs"] for s in data["studies"]):
        lines += ["", "Unknown provenance: runs recorded before the store kept provenance; they count as "
                  "compatible with any other."]
    labels = [_label(f) for f in data["numerics_fields"]]
    if more:
        labels = [label.replace("JAX settings", "settings (each one both runs hold)") for label in labels]
    lines += ["", "Numbers are comparable bit for bit between runs of equal " + ", ".join(labels) + ".", ""]
    return lines
