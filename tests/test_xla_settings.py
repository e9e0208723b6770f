"""The package's JAX/XLA settings change speed only: the unrolled threefry lowering on the CPU
gives the random bits of JAX's own (rolled) CPU lowering."""

import os
import subprocess
import sys

import multiadvisor.learner  # noqa: F401  (applies the lowering)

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
    script = "import multiadvisor.learner\n" + DRAWS + "\nprint(rolled(), draws())"
    theirs = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True)
    was_rolled, bits = theirs.stdout.split(" ", 1)
    assert was_rolled == "True"  # the opt-out keeps JAX's rolled loop
    assert bits.strip() == namespace["draws"]()
