"""Resumable training: the fused loop's whole carry saved at chunk boundaries, and picked up again.

A run of the fused loop (``Trainer.run_chunk`` or ``run_chunk_batch``, one or many agents) is
a sequence of chunks of ``chunk_steps`` steps, each a pure function of the carry: the agent
state (with the Adam moments), the replay buffer, the PRNG key, the environment state, the
episode counters and the episode log. Saved between two chunks and loaded again, the carry
continues exactly where it stopped, so a run that is killed and restarted ends with the
episode rows (and agent) of the run that was never stopped, bit for bit.

The file is an ``.npz`` of plain arrays (it loads with ``allow_pickle=False``), written
atomically (a temporary file in the same folder, fsynced, then ``os.replace``), holding:

- ``format``: ``"multiadvisor-carry"``; ``format_version``: 1
- ``fingerprint_json``: what the run was started with (config, task, seed, episodes, advice
  digest, ...); a checkpoint of another run is refused, never resumed. Its ``numerics``
  entry (``NUMERICS_KEY``), where the caller gives one, says what computed the carry (the
  versions, device and settings that change float roundings): a carry resumed elsewhere
  would not end as the uninterrupted run, so it is refused with its own message. The entry
  is compared only where both the checkpoint and the caller hold it: a checkpoint written
  without it is resumed anywhere (and saved with the caller's from then on).
- ``history_json`` (where the caller keeps one, ``run_resumable``'s ``history``): the
  processes that computed the carry so far, in order, each ``{"code_version": ...,
  "seconds": ...}``; a checkpoint written without it stands for one earlier process whose
  code and time are unknown (``None``).
- one array per carry leaf, named ``carry/agent/critics/q_a/w1`` and so on; typed PRNG keys
  are stored as their key data.
"""

from __future__ import annotations

import hashlib
import json
import os
import pathlib
import time
import zipfile
from typing import Any, Callable, Mapping

import jax
import jax.numpy as jnp
import numpy as np

from multiadvisor._paths import atomic_write

from . import checkpoint

FORMAT = "multiadvisor-carry"
FORMAT_VERSION = 1
_HEADER = ("format", "format_version", "fingerprint_json")
_HISTORY = "history_json"  # optional: the processes that computed the carry
DEFAULT_EVERY_S = 300.0
#: the fingerprint entry that says what computed the carry (compared on its own, and only
#: when the checkpoint has it)
NUMERICS_KEY = "numerics"


def digest(array: Any) -> str:
    """A short SHA-256 of an array's dtype, shape and bytes (e.g. an advice table), for fingerprints."""
    array = np.ascontiguousarray(np.asarray(array))
    h = hashlib.sha256(f"{array.dtype.str}{array.shape}".encode())
    h.update(array.tobytes())
    return h.hexdigest()[:16]


def _is_key(leaf: Any) -> bool:
    return jnp.issubdtype(leaf.dtype, jax.dtypes.prng_key)


def _plain(carry: Any) -> Any:
    """The carry with typed PRNG keys replaced by their (uint32) key data."""
    return jax.tree_util.tree_map(lambda x: jax.random.key_data(x) if _is_key(x) else x, carry)


def _canonical(fingerprint: Mapping[str, Any]) -> str:
    return json.dumps(dict(fingerprint), sort_keys=True, default=str)


def save_carry(path: str | os.PathLike, carry: Any, fingerprint: Mapping[str, Any],
               history: list[dict] | None = None) -> pathlib.Path:
    """Write ``carry`` (a pytree of arrays, e.g. ``train.Carry``) with its ``fingerprint``
    (and the ``history`` of the processes that computed it, when given), atomically."""
    path = pathlib.Path(path)
    arrays = checkpoint.flatten(jax.device_get(_plain(carry)), "carry")
    entries = {
        "format": np.asarray(FORMAT),
        "format_version": np.asarray(FORMAT_VERSION, np.int64),
        "fingerprint_json": np.asarray(_canonical(fingerprint)),
        **({} if history is None else {_HISTORY: np.asarray(json.dumps(list(history)))}),
        **arrays,
    }
    with atomic_write(path) as handle:
        np.savez(handle, **entries)
    return path


#: fingerprint entries that say what computed a carry, not which run it is: the ``numerics``
#: of ``provenance.carry_numerics`` and the JAX version the commands also record beside it
_SOFTWARE_KEYS = (NUMERICS_KEY, "jax")


def _differences(stored: dict, given: dict) -> str:
    keys = sorted(set(stored) | set(given))
    parts = [f"{k}: checkpoint {stored.get(k, '<absent>')!r}, now {given.get(k, '<absent>')!r}"
             for k in keys if stored.get(k, "<absent>") != given.get(k, "<absent>")]
    return "; ".join(parts[:4]) + (f"; and {len(parts) - 4} more" if len(parts) > 4 else "")


def load_carry(path: str | os.PathLike, template: Any, fingerprint: Mapping[str, Any]) -> Any:
    """The carry saved at ``path``, shaped like ``template`` (arrays or ``jax.eval_shape``
    structs). ValueError naming the file for a missing, corrupt or foreign file, and for a
    checkpoint whose fingerprint differs from ``fingerprint`` (another run's)."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such training checkpoint")
    try:
        with open(path, "rb") as handle:
            arrays = checkpoint._read_npz(handle, path)
    except OSError as error:
        raise ValueError(f"{path}: cannot be read: {error}") from None
    marker = arrays.get("format")
    if marker is None or marker.dtype.kind != "U" or marker.shape != () or str(marker) != FORMAT:
        raise ValueError(f"{path}: not a multiadvisor training checkpoint (no 'format' = {FORMAT!r} entry)")
    for name in _HEADER:
        if name not in arrays:
            raise ValueError(f"{path}: training checkpoint header is missing {name!r}")
    version = checkpoint._scalar(arrays, "format_version", "iu", path)
    if version != FORMAT_VERSION:
        raise ValueError(f"{path}: training checkpoint format_version {version}; this multiadvisor reads {FORMAT_VERSION}")
    try:
        stored = json.loads(checkpoint._scalar(arrays, "fingerprint_json", "U", path))
    except ValueError as error:
        raise ValueError(f"{path}: training checkpoint fingerprint does not parse: {error}") from None
    if not isinstance(stored, dict):
        raise ValueError(f"{path}: training checkpoint fingerprint is not an object")
    given = json.loads(_canonical(fingerprint))
    # the run's arguments first (the user can act on them), then what computed the carry
    run_stored, run_given = ({k: v for k, v in f.items() if k not in _SOFTWARE_KEYS} for f in (stored, given))
    if run_stored != run_given:
        raise ValueError(f"{path}: a training checkpoint of another run ({_differences(run_stored, run_given)}); "
                         "delete it to start afresh, or give the arguments it was made with")
    computed, here = {}, {}
    for key in _SOFTWARE_KEYS:  # compared only where both hold it
        if key in stored and key in given and stored[key] != given[key]:
            if key == NUMERICS_KEY and isinstance(stored[key], dict) and isinstance(given[key], dict):
                computed.update(stored[key])
                here.update(given[key])
            else:
                computed[key], here[key] = stored[key], given[key]
    if computed != here:
        raise ValueError(f"{path}: a training checkpoint computed by other software or another kind of machine "
                         f"({_differences(computed, here)}); it would not continue as the run it stopped: resume "
                         "it where it was computed, or delete it to start afresh")
    body = {k: v for k, v in arrays.items() if k not in _HEADER and k != _HISTORY}
    keys = [_is_key(leaf) for leaf in jax.tree_util.tree_leaves(template)]
    plain = jax.eval_shape(_plain, template)
    expected = {name for name, _ in checkpoint.leaf_paths(plain, "carry")}
    unexpected = sorted(set(body) - expected)
    if unexpected:
        raise ValueError(f"{path}: training checkpoint holds unexpected arrays {unexpected[:5]}")
    loaded = checkpoint.unflatten(plain, "carry", body, path)
    leaves, tree = jax.tree_util.tree_flatten(loaded)
    leaves = [jax.random.wrap_key_data(x) if is_key else x for x, is_key in zip(leaves, keys)]
    return jax.tree_util.tree_unflatten(tree, leaves)


def load_history(path: str | os.PathLike) -> list[dict]:
    """The processes that computed the carry saved at ``path``, in order (``history_json``):
    one ``{"code_version": None, "seconds": None}`` for a checkpoint written without it."""
    path = pathlib.Path(path)
    try:
        with np.load(path, allow_pickle=False) as arrays:
            if _HISTORY not in arrays.files:
                return [{"code_version": None, "seconds": None}]
            text = arrays[_HISTORY]
    except (OSError, ValueError, zipfile.BadZipFile) as error:
        raise ValueError(f"{path}: cannot read the training checkpoint's history: {error}") from None
    try:
        history = json.loads(str(text))
        if not isinstance(history, list) or not all(isinstance(h, dict) for h in history):
            raise ValueError("not a list of objects")
    except ValueError as error:
        raise ValueError(f"{path}: the training checkpoint's history does not parse: {error}") from None
    return history


def run_resumable(
    init: Callable[[], Any],
    run_chunk: Callable[[Any], Any],
    finished: Callable[[Any], bool],
    path: str | os.PathLike | None,
    fingerprint: Mapping[str, Any],
    every_s: float = DEFAULT_EVERY_S,
    on_chunk: Callable[[Any], None] | None = None,
    on_save: Callable[[Any], None] | None = None,
    stop_after_chunks: int | None = None,
    clock: Callable[[], float] = time.monotonic,
    history: list[dict] | None = None,
    code_version: str | None = None,
) -> tuple[Any, bool]:
    """Runs chunks until ``finished(carry)``, from the checkpoint at ``path`` when there is
    one (else from ``init()``), saving the carry there at the first chunk boundary after
    every ``every_s`` seconds (0: after every chunk). ``path`` None: no checkpoints.
    ``stop_after_chunks``: return after that many chunks of this call, saving first (a
    programmatic interruption). Returns (carry, finished). The caller removes the
    checkpoint once it has stored the run's results.

    ``history``: a list that this call fills with the processes that computed the carry (the
    checkpoint's ``load_history``, then this one's ``{"code_version": code_version,
    "seconds": ...}``, its time by ``clock``), kept in each checkpoint it saves: a run
    resumed across processes adds up their times and names every code that computed it."""
    if every_s < 0:
        raise ValueError(f"the checkpoint interval must be >= 0 seconds, got {every_s}")
    path = None if path is None else pathlib.Path(path)
    if path is not None and path.exists():
        template = jax.eval_shape(init)
        carry = load_carry(path, template, fingerprint)
        earlier = load_history(path) if history is not None else []
    else:
        carry, earlier = init(), []
    this = {"code_version": code_version, "seconds": 0.0}
    if history is not None:
        history[:] = [*earlier, this]
    start = last = clock()
    chunks = 0
    while not finished(carry):
        carry = run_chunk(carry)
        chunks += 1
        if on_chunk is not None:
            on_chunk(carry)
        stopping = stop_after_chunks is not None and chunks >= stop_after_chunks
        now = clock()
        this["seconds"] = now - start
        if path is not None and (stopping or now - last >= every_s) and not finished(carry):
            save_carry(path, carry, fingerprint, history)
            last = clock()
            if on_save is not None:
                on_save(carry)
        if stopping:
            return carry, bool(finished(carry))
    return carry, True
