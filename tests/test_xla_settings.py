"""The package's JAX/XLA settings: the unrolled threefry lowering on the CPU gives the random
bits of JAX's own (rolled) CPU lowering; importing the package leaves XLA_FLAGS alone, the
command line sets them, the opt-in (``multiadvisor.use_all_cores()``) works before JAX starts
and refuses after, and the fast path says once when it would help. Each in a fresh process."""

import os
import platform
import subprocess
import sys

import pytest

import multiadvisor.learner.bdpi  # noqa: F401  (applies the lowering)

DRAWS = """
import jax, jax.numpy as jnp, numpy as np

def draws():
    a, b = jax.random.split(jax.random.key(1234))
    bits = jax.random.bits(a, (3, 517), jnp.uint32)
    u = jax.vmap(lambda k: jax.random.uniform(k, (5,)))(jax.random.split(b, 7))
    return np.asarray(bits).tobytes().hex() + " " + np.asarray(u).tobytes().hex()

def rolled():
    lowered = jax.jit(lambda k: jax.random.bits(k, (8, 256), jnp.uint32)).lower(jax.random.key(0))
    return "while" in lowered.compile().as_text()
"""


def test_unrolled_threefry_gives_the_bits_of_jax_own_lowering():
    namespace = {}
    exec(DRAWS, namespace)
    assert not namespace["rolled"]()  # the package's lowering: no loop over the rounds
    env = {**os.environ, "MULTIADVISOR_KEEP_XLA_FLAGS": "1", "JAX_PLATFORMS": "cpu"}
    script = "import multiadvisor.learner.bdpi\n" + DRAWS + "\nprint(rolled(), draws())"
    theirs = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True)
    was_rolled, bits = theirs.stdout.split(" ", 1)
    assert was_rolled == "True"  # the opt-out keeps JAX's rolled loop
    assert bits.strip() == namespace["draws"]()


# -- who sets XLA_FLAGS: the package's own processes and the opt-in, never the import --------

def _python(script: str, **env: str) -> subprocess.CompletedProcess:
    base = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "MULTIADVISOR_USE_ALL_CORES",
                                                            "MULTIADVISOR_KEEP_XLA_FLAGS", "MULTIADVISOR_DEVICES",
                                                            "ONEDNN_MAX_CPU_ISA", "DNNL_MAX_CPU_ISA")}
    return subprocess.run([sys.executable, "-c", script], env={**base, "JAX_PLATFORMS": "cpu", **env},
                          capture_output=True, text=True, timeout=120)


def _cores() -> int:
    from multiadvisor._xla import usable_cores

    return usable_cores()


def test_import_leaves_xla_flags_and_devices_alone():
    script = (
        "import os, multiadvisor, multiadvisor.learner, multiadvisor.experiments.runner\n"
        "import jax\n"
        "print(repr(os.environ.get('XLA_FLAGS')), jax.local_device_count())\n"
    )
    done = _python(script)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["None", "1"]
    done = _python(script, XLA_FLAGS="--xla_cpu_enable_fast_min_max=false")
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["'--xla_cpu_enable_fast_min_max=false'", "1"]


# A sub-command that reports what JAX made: cli.main must set the flags before it is imported.
PROBE = """
import dataclasses, os, sys, types
from multiadvisor import cli

probe = types.ModuleType("probe_command")
@dataclasses.dataclass(frozen=True)
class Args:
    pass
def run(args):
    import jax
    print(os.environ.get("XLA_FLAGS"), "|", jax.local_device_count())
    return 0
probe.Args, probe.run = Args, run
sys.modules["probe_command"] = probe
cli.COMMANDS["probe"] = ("probe_command", "prints the XLA flags and devices")
sys.exit(cli.main(["probe"]))
"""


def test_the_command_line_sets_one_device_per_core_and_keeps_the_users_flags():
    done = _python(PROBE)
    assert done.returncode == 0, done.stderr
    flags, devices = done.stdout.rsplit("|", 1)
    assert int(devices) == _cores()
    assert f"--xla_force_host_platform_device_count={_cores()}" in flags
    assert "--xla_cpu_experimental_ynn_fusion_type=" in flags
    done = _python(PROBE, XLA_FLAGS="--xla_force_host_platform_device_count=3")  # the user's own count stays
    assert done.returncode == 0, done.stderr
    flags, devices = done.stdout.rsplit("|", 1)
    assert int(devices) == 3 and flags.count("device_count") == 1
    done = _python(PROBE, MULTIADVISOR_KEEP_XLA_FLAGS="1")  # the opt-out
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["None", "|", "1"]


def test_the_opt_in_works_before_jax_starts():
    done = _python(
        "import os, multiadvisor\n"
        "multiadvisor.use_all_cores()\n"
        "multiadvisor.use_all_cores()  # twice: harmless\n"
        "import jax\n"
        "jax.devices()\n"
        "multiadvisor.use_all_cores()  # again after the start: it is in effect, no complaint\n"
        "print(os.environ['XLA_FLAGS'], '|', jax.local_device_count())\n"
    )
    assert done.returncode == 0, done.stderr
    flags, devices = done.stdout.rsplit("|", 1)
    assert int(devices) == _cores() and f"device_count={_cores()}" in flags
    # the same through the environment (how Ray workers opt in)
    done = _python("import multiadvisor, jax; print(jax.local_device_count())", MULTIADVISOR_USE_ALL_CORES="1")
    assert done.returncode == 0, done.stderr
    assert int(done.stdout) == _cores()
    done = _python("import multiadvisor", MULTIADVISOR_USE_ALL_CORES="yes")
    assert done.returncode != 0 and "MULTIADVISOR_USE_ALL_CORES must be 1" in done.stderr


X86 = platform.machine().lower() in ("x86_64", "amd64")


def test_the_package_settings_cap_onednn_at_avx2_on_x86_and_keep_the_users_cap():
    script = "import os, multiadvisor\nmultiadvisor.use_all_cores()\nprint(os.environ.get('ONEDNN_MAX_CPU_ISA'))\n"
    done = _python(script)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == (["AVX2"] if X86 else ["None"])
    for name in ("ONEDNN_MAX_CPU_ISA", "DNNL_MAX_CPU_ISA"):  # the user's cap, under either name, stays
        done = _python(f"import os, multiadvisor\nmultiadvisor.use_all_cores()\nprint(os.environ.get({name!r}), "
                       "os.environ.get('ONEDNN_MAX_CPU_ISA'))", **{name: "ALL"})
        assert done.returncode == 0, done.stderr
        assert done.stdout.split() == ["ALL", "ALL" if name == "ONEDNN_MAX_CPU_ISA" else "None"]
    done = _python(script, MULTIADVISOR_KEEP_XLA_FLAGS="1")  # the opt-out leaves it too
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["None"]
    done = _python(script.replace("multiadvisor.use_all_cores()", "import multiadvisor.learner"))  # import alone
    assert done.stdout.split() == ["None"]


PRODUCT = """
import multiadvisor
multiadvisor.use_all_cores()  # the package's XLA settings (with the library's fusions XLA takes another path)
import hashlib, numpy as np, jax, jax.numpy as jnp
rng = np.random.default_rng(0)
hidden, weights = (jnp.asarray(rng.standard_normal(s).astype(np.float32)) for s in ((256, 256), (256, 5)))
print(hashlib.sha1(np.asarray(jax.jit(jnp.matmul)(hidden, weights)).tobytes()).hexdigest())
"""


def _has_avx2() -> bool:
    try:
        return {"avx2", "fma"} <= set(next(line for line in open("/proc/cpuinfo") if line.startswith("flags")).split())
    except (OSError, StopIteration):
        return False


@pytest.mark.skipif(not (X86 and _has_avx2()), reason="oneDNN's AVX2 kernels need an x86-64 CPU with AVX2")
def test_the_cap_reaches_the_matrix_products():
    """The cap is what oneDNN reads for XLA's matrix products (an actor's 256 x 5 output layer
    here): its SSE4.1 and AVX2 kernels give other bits on any CPU that has both."""
    sums = {isa: _python(PRODUCT, ONEDNN_MAX_CPU_ISA=isa) for isa in ("SSE41", "AVX2")}
    sums["the package's"] = _python(PRODUCT)  # the cap use_all_cores sets, in the process itself
    assert all(done.returncode == 0 for done in sums.values()), [d.stderr for d in sums.values()]
    assert sums["SSE41"].stdout != sums["AVX2"].stdout
    assert sums["the package's"].stdout == sums["AVX2"].stdout


def test_the_opt_in_complains_once_jax_has_started():
    done = _python(
        "import os, jax\n"
        "jax.devices()\n"
        "import multiadvisor\n"
        "try:\n"
        "    multiadvisor.use_all_cores()\n"
        "except RuntimeError as error:\n"
        "    print('refused:', error)\n"
        "print(repr(os.environ.get('XLA_FLAGS')))\n"
    )
    assert done.returncode == 0, done.stderr
    assert "refused: multiadvisor.use_all_cores() must run before JAX starts its backends" in done.stdout
    assert "1 cpu device(s)" in done.stdout
    assert done.stdout.strip().endswith("None")  # nothing half-applied


WARNS = """
import warnings, jax, jax.numpy as jnp
import multiadvisor
from multiadvisor.envs import five_rooms
from multiadvisor.learner import train
from multiadvisor.learner.config import BDPIConfig

trainer = train.make_trainer(BDPIConfig(backend="tabular"), 5, chunk_steps=1)
env = train.five_rooms_env()
params = jax.tree_util.tree_map(lambda x: x[:4], five_rooms.all_params())
advice = jnp.broadcast_to(train.uniform_advice(env.num_observations, env.num_actions),
                          (4, env.num_observations, env.num_actions))
carry = jax.eval_shape(jax.vmap(trainer.init), jax.random.split(jax.random.key(0), 4), params, advice)
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    for _ in range(2):  # traced only, nothing is computed
        jax.eval_shape(lambda c: trainer.run_chunk_batch(c), carry)
print(len(caught))
for w in caught:
    print(w.message)
"""


def test_the_fast_path_says_once_that_the_opt_in_would_help():
    done = _python(WARNS)
    assert done.returncode == 0, done.stderr
    count, *messages = done.stdout.strip().splitlines()
    if _cores() == 1:  # nothing to gain on one core
        assert count == "0"
        return
    assert count == "1", done.stdout
    assert "multiadvisor.use_all_cores()" in messages[0] and f"{_cores()} cores are usable" in messages[0]
    for opted_in in ({"MULTIADVISOR_USE_ALL_CORES": "1"}, {"MULTIADVISOR_DEVICES": "1"}):  # no hint then
        done = _python(WARNS, **opted_in)
        assert done.returncode == 0, done.stderr
        assert done.stdout.split()[0] == "0"
