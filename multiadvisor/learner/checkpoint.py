"""The agent checkpoint file: a NumPy ``.npz`` that loads without running code.

Contents (every entry a plain, non-object array, so ``np.load(path, allow_pickle=False)``
reads it):

- ``format``: the string ``"multiadvisor-agent"``; ``format_version``: the integer 1
- ``config_json``: ``BDPIConfig.to_json()``; ``meta_json``: doors, family, member, seed, episodes,
  num_observations, num_actions, index_inputs, includes_critics and the package version
- one array per pytree leaf, named by its path: ``actor`` (a tabular actor) or ``actor/w1``,
  ``actor/b1``, ... (a network); with critics also ``critics/q_a/...``, ``critics/opt_a/0/mu/w1``,
  ``actor_opt/0/count`` and so on.

This module knows the file, not the agent: ``write_checkpoint`` and ``read_checkpoint``
move named arrays and JSON, and ``unflatten`` puts arrays back into a template pytree,
checking every name, shape and dtype. Every failure to read is a ValueError naming the
file and the problem.
"""

from __future__ import annotations

import json
import os
import pathlib
import zipfile
import zlib
from typing import Any, Mapping

import jax
import jax.numpy as jnp
import numpy as np

from multiadvisor._paths import atomic_write

from .config import BDPIConfig

FORMAT = "multiadvisor-agent"
FORMAT_VERSION = 1
_HEADER_KEYS = ("format", "format_version", "config_json", "meta_json")


class MissingCheckpoint(ValueError):
    """A checkpoint file that is not there (stores are committed without their agents)."""


def package_version() -> str:
    try:
        from importlib.metadata import PackageNotFoundError, version

        return version("multiadvisor")
    except PackageNotFoundError:  # running from a source tree that was never installed
        return "unknown"


def _key_name(key: Any) -> str:
    for attribute in ("name", "key", "idx"):  # GetAttrKey, DictKey, SequenceKey
        if hasattr(key, attribute):
            return str(getattr(key, attribute))
    raise TypeError(f"unsupported pytree key {key!r}")


def leaf_paths(tree: Any, prefix: str) -> list[tuple[str, Any]]:
    """(name, leaf) for every leaf of ``tree``, named ``prefix/path/to/leaf``."""
    leaves = jax.tree_util.tree_flatten_with_path(tree)[0]
    return [("/".join([prefix, *(_key_name(k) for k in path)]), leaf) for path, leaf in leaves]


def flatten(tree: Any, prefix: str) -> dict[str, np.ndarray]:
    """The leaves of ``tree`` as NumPy arrays named by their paths."""
    return {name: np.asarray(leaf) for name, leaf in leaf_paths(tree, prefix)}


def unflatten(template: Any, prefix: str, arrays: Mapping[str, np.ndarray], source: Any) -> Any:
    """``template`` (a pytree of arrays or ShapeDtypeStructs) with each leaf read from
    ``arrays``; ValueError naming ``source`` for a missing, misshapen or mistyped array."""
    leaves = []
    for name, like in leaf_paths(template, prefix):
        if name not in arrays:
            raise ValueError(f"{source}: checkpoint is missing the array {name!r}")
        value = arrays[name]
        if value.shape != tuple(like.shape):
            raise ValueError(f"{source}: array {name!r} has shape {value.shape}, expected {tuple(like.shape)}")
        if not np.can_cast(value.dtype, like.dtype, casting="same_kind"):
            raise ValueError(f"{source}: array {name!r} has dtype {value.dtype}, expected {like.dtype}")
        leaves.append(jnp.asarray(value, dtype=like.dtype))
    return jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(template), leaves)


def write_checkpoint(path: str | os.PathLike, config: BDPIConfig, meta: Mapping[str, Any], arrays: Mapping[str, np.ndarray]) -> pathlib.Path:
    """Write the checkpoint to ``path`` atomically (see ``atomic_write``)."""
    path = pathlib.Path(path)
    clash = set(arrays) & set(_HEADER_KEYS)
    if clash:
        raise ValueError(f"array names {sorted(clash)} clash with the checkpoint header")
    entries = {
        "format": np.asarray(FORMAT),
        "format_version": np.asarray(FORMAT_VERSION, np.int64),
        "config_json": np.asarray(config.to_json()),
        "meta_json": np.asarray(json.dumps(dict(meta), sort_keys=True)),
        **{name: np.asarray(value) for name, value in arrays.items()},
    }
    for name, value in entries.items():
        if value.dtype.hasobject:  # would need pickle to load
            raise ValueError(f"array {name!r} has an object dtype; checkpoints hold plain arrays only")
    with atomic_write(path) as handle:
        np.savez(handle, **entries)  # a file object: savez does not append ".npz"
    return path


def _scalar(arrays: Mapping[str, np.ndarray], name: str, kind: str, source: Any):
    value = arrays[name]
    if value.shape != () or value.dtype.kind not in kind:
        raise ValueError(f"{source}: header entry {name!r} is malformed (shape {value.shape}, dtype {value.dtype})")
    return value.item()


def _read_npz(handle, path) -> dict[str, np.ndarray]:
    """Every entry of the .npz open in ``handle``, or a ValueError saying why not."""
    magic = handle.read(6)
    handle.seek(0)
    if magic.startswith(b"\x93NUMPY"):
        raise ValueError(f"{path}: not a multiadvisor checkpoint (a .npy array, not an .npz archive)")
    if not magic.startswith(b"PK"):  # every zip archive, hence every .npz, starts so
        raise ValueError(f"{path}: not a multiadvisor checkpoint (not an .npz archive)")
    corrupt = f"{path}: not a readable .npz archive (truncated or corrupt)"
    if not magic.startswith((b"PK\x03\x04", b"PK\x05\x06")):  # what np.load takes for a zip (else: a pickle)
        raise ValueError(f"{corrupt}: its zip header is damaged ({magic[:4]!r})")
    try:
        with np.load(handle, allow_pickle=False) as loaded:  # lazy: read every entry while open
            return {name: loaded[name] for name in loaded.files}
    except ValueError as error:
        if "allow_pickle" in str(error):
            raise ValueError(f"{path}: holds an object array (pickled data), which checkpoints never do; not loaded") from None
        raise ValueError(f"{corrupt}: {error}") from None
    # zipfile: NotImplementedError for an unsupported compression method, RuntimeError for an encrypted member
    except (zipfile.BadZipFile, zlib.error, EOFError, KeyError, OSError, NotImplementedError, RuntimeError) as error:
        raise ValueError(f"{corrupt}: {error}") from None


def read_checkpoint(path: str | os.PathLike) -> tuple[BDPIConfig, dict[str, Any], dict[str, np.ndarray]]:
    """(config, meta, arrays) of a checkpoint, arrays without the header entries.

    ValueError naming ``path`` for a missing, truncated or non-npz file, one without our
    ``format`` marker, an unsupported ``format_version``, object (pickled) arrays, or a
    header that does not parse.
    """
    path = pathlib.Path(path)
    if path.is_dir():
        raise ValueError(f"{path}: is a directory, not an agent checkpoint")
    if not path.is_file():
        raise MissingCheckpoint(f"{path}: no such checkpoint file")
    try:
        with open(path, "rb") as handle:  # ours to close, whatever np.load makes of it
            arrays = _read_npz(handle, path)
    except OSError as error:
        raise ValueError(f"{path}: cannot be read: {error}") from None
    if "format" not in arrays or arrays["format"].dtype.kind != "U" or arrays["format"].shape != () or str(arrays["format"]) != FORMAT:
        raise ValueError(f"{path}: not a multiadvisor checkpoint (no 'format' = {FORMAT!r} entry)")
    for name in _HEADER_KEYS:
        if name not in arrays:
            raise ValueError(f"{path}: checkpoint header is missing {name!r}")
    version = _scalar(arrays, "format_version", "iu", path)
    if version > FORMAT_VERSION:
        raise ValueError(
            f"{path}: checkpoint format_version {version} is newer than this multiadvisor reads "
            f"({FORMAT_VERSION}); upgrade multiadvisor"
        )
    if version != FORMAT_VERSION:
        raise ValueError(f"{path}: unsupported checkpoint format_version {version} (this multiadvisor reads {FORMAT_VERSION})")
    try:
        config = BDPIConfig.from_json(_scalar(arrays, "config_json", "U", path))
        meta = json.loads(_scalar(arrays, "meta_json", "U", path))
    except (ValueError, TypeError) as error:  # JSONDecodeError is a ValueError
        raise ValueError(f"{path}: checkpoint header does not parse: {error}") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: checkpoint meta_json is not an object")
    return config, meta, {k: v for k, v in arrays.items() if k not in _HEADER_KEYS}
