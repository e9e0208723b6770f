"""The Ray executor: each batch of runs a Ray task, on a cluster or on this machine.

``pip install 'multiadvisor[ray]'``; the study command uses it with ``--executor ray``.

- Each ``BatchJob`` becomes one task (``run_batch``) that asks for ``num_cpus`` CPUs and, for
  the neural backend on GPU nodes, ``num_gpus`` GPUs. A CPU task splits its batch over as
  many XLA CPU devices as it asks for CPUs (``worker_env``), so Ray's accounting of a node's
  cores holds: no more tasks' devices than cores. The job's advice tables go through
  Ray's object store (``ray.put``); the rest of the job (specs, config) is small and travels
  with the task. The family is pickled once and unpickled once per worker process, so a
  worker compiles each batch shape once, not once per task.
- Outcomes come back in completion order; the runner, in the driver, records each as it
  arrives: only the driver writes the results store, and a lost driver loses at most the
  tasks in flight (the study resumes like any other).
- A task whose worker dies (killed, node lost) is retried by Ray up to ``max_retries``
  times; past that, or when the task fails at the Ray level, its outcome carries the
  error, so its runs are recorded as failed, never lost.
- The driver's JAX settings (``JAX_PLATFORMS``, ``XLA_FLAGS``, ...) reach the workers through
  the tasks' ``runtime_env``, so every worker computes what the local executor would: the
  same episode rows, bit for bit on the tabular backend (whose numbers do not depend on the
  device split).
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import math
import os
import shlex
import signal
import socket
import threading
import time
import warnings
from typing import Any, Iterator, Sequence

import numpy as np

from .._xla import DEVICE_COUNT_FLAG, OPT_IN_ENV, user_xla_flags
from .executors import BatchJob, BatchOutcome, ProgressFn, raise_terminated, run_job

INSTALL_HINT = "--executor ray needs Ray: pip install 'multiadvisor[ray]'"

#: environment variables of the driver that workers get too (when set): they decide how
#: JAX computes, and so the numbers. JAX_PLATFORMS is left out when tasks ask for GPUs.
FORWARDED_ENV = ("JAX_PLATFORMS", "XLA_FLAGS", "JAX_ENABLE_X64", "JAX_DEFAULT_MATMUL_PRECISION",
                 "MULTIADVISOR_KEEP_XLA_FLAGS", "MULTIADVISOR_JAX_CACHE", "MULTIADVISOR_AGENT_GROUP",
                 "MULTIADVISOR_DEVICES", "ONEDNN_MAX_CPU_ISA", "DNNL_MAX_CPU_ISA")

MIB = 2 ** 20


class RayUnavailable(ValueError):
    """Ray is not installed, or the cluster cannot be reached (a ValueError: the command line
    prints it as a plain error)."""


def _import_ray():
    try:
        import ray
    except ImportError as error:
        raise RayUnavailable(INSTALL_HINT) from error
    return ray


#: an HTTP/2 client's first bytes, its connection preface and an empty SETTINGS frame: both ports
#: of a Ray head that an address names (the GCS, the Ray Client server) speak gRPC over HTTP/2
#: and send a SETTINGS frame of their own first
HTTP2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes(3) + b"\x04" + bytes(5)


def _check_reachable(address: str, timeout_s: float = 10.0, tls: bool = False) -> None:
    """RayUnavailable where nothing answers at a ``HOST:PORT`` (or ``ray://HOST:PORT``)
    address, or where what answers does not speak gRPC (no HTTP/2 SETTINGS frame), each within
    ``timeout_s`` in all: ``ray.init`` would wait for a cluster there for minutes, up to some
    twenty at a port that accepts and stays silent. A service that speaks HTTP/2 passes (the
    head's other port among them, where Ray fails within half a minute). With TLS (``tls``,
    or ``RAY_USE_TLS``) the handshake comes first: only the connection is tested. Other
    addresses (``auto``) are left to Ray."""
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not port.isdigit() or not host:
        return
    where = f"cannot reach the Ray cluster at {address!r}"
    deadline = time.monotonic() + timeout_s
    try:
        conn = socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s)
    except OSError as error:
        raise RayUnavailable(f"{where}: nothing answers at {host}:{port} ({error.strerror or error})") from None
    with conn:
        if tls or os.environ.get("RAY_USE_TLS", "0").lower() in ("1", "true"):
            return
        frame = b""
        try:
            conn.settimeout(max(deadline - time.monotonic(), 0.01))
            conn.sendall(HTTP2_PREFACE)
            while len(frame) < 9:
                conn.settimeout(max(deadline - time.monotonic(), 0.01))  # one deadline, however it trickles
                chunk = conn.recv(9 - len(frame))
                if not chunk:
                    break
                frame += chunk
        except OSError:  # a timeout, or a reset
            pass
    if len(frame) < 9 or frame[3] != 0x04 or frame[5:9] != bytes(4):  # type SETTINGS, on stream 0
        raise RayUnavailable(f"{where}: {host}:{port} answers, but sends no gRPC reply within {timeout_s:g} s: "
                             "not a Ray head's port; a head listens on its GCS port (6379 by default) and, for "
                             "ray://, on its Ray Client port (10001)")


class RayExecutor:
    """Runs every job as a Ray task.

    ``address``: the cluster to join (``'auto'``, ``'HEAD:6379'``, ``'ray://HEAD:10001'``);
    None: ``$RAY_ADDRESS`` if set, otherwise a cluster started on this machine (its size and
    any other ``ray.init`` argument from ``init_options``, e.g. ``{"num_cpus": 2}``). When
    Ray is already initialised in this process, its session is used as it is.
    ``num_cpus`` and ``num_gpus`` are what each task asks for (``num_cpus``: a whole number,
    the XLA CPU devices a CPU task splits its batch over); ``max_retries``: how often Ray
    reruns a task whose worker died. ``close()`` shuts Ray down only if this object
    started it.
    """

    name = "ray"

    def __init__(self, address: str | None = None, num_cpus: int = 1, num_gpus: float = 0.0,
                 max_retries: int = 3, init_options: dict | None = None):
        cpus = task_cpus(num_cpus)
        if not 0 <= float(num_gpus) < float("inf"):
            raise ValueError(f"--num-gpus must be 0 or more (and finite), got {num_gpus}")
        if int(max_retries) != max_retries or max_retries < 0:
            raise ValueError(f"--max-retries must be a whole number, 0 or more; got {max_retries}")
        env = worker_env(gpus=float(num_gpus) > 0, cpus=cpus)  # checked before Ray starts
        ray = _import_ray()
        self._ray = ray
        self.num_cpus = cpus
        self.num_gpus = float(num_gpus)
        self.max_retries = int(max_retries)
        self._started = False
        self._caller_sigterm: Any = None  # the SIGTERM handler before ray.init, where this object started Ray
        self._families: dict[str, Any] = {}  # family digest -> ObjectRef of its pickle
        if not ray.is_initialized():
            self._init(address or os.environ.get("RAY_ADDRESS") or None, dict(init_options or {}))
        self._check_feasible()
        options: dict[str, Any] = {"num_cpus": self.num_cpus, "max_retries": self.max_retries,
                                   "retry_exceptions": False}
        if self.num_gpus:
            options["num_gpus"] = self.num_gpus
        options["runtime_env"] = {"env_vars": env}
        self._task = ray.remote(run_batch).options(**options)
        self._probe = ray.remote(worker_provenance).options(**options)
        self._provenance: dict | None = None

    def _check_feasible(self) -> None:
        """ValueError where no node of the cluster has the CPUs and GPUs a task asks for: Ray
        would wait for one for ever, and its warning goes to logs the driver does not show.
        (An autoscaler's nodes yet to come are not seen: start one first.)"""
        try:
            nodes = [node["Resources"] for node in self._ray.nodes() if node.get("Alive")]
        except Exception:  # noqa: BLE001 - a cluster that cannot list its nodes is not checked
            return
        if any(r.get("CPU", 0) >= self.num_cpus and r.get("GPU", 0) >= self.num_gpus for r in nodes):
            return
        kinds = sorted({(r.get("CPU", 0), r.get("GPU", 0)) for r in nodes}, reverse=True)
        have = "; ".join(f"{cpu:g} CPUs, {gpu:g} GPUs" for cpu, gpu in kinds[:5]) or "no node"
        gpus = f" and {self.num_gpus:g} GPU(s)" if self.num_gpus else ""
        self.close()
        raise ValueError(f"no node of the Ray cluster has the {self.num_cpus} CPU(s){gpus} that each task asks for "
                         f"(--num-cpus, --num-gpus): its nodes have {have}")

    def _init(self, address: str | None, init_options: dict) -> None:
        ray = self._ray
        options: dict[str, Any] = {"logging_level": logging.WARNING, "log_to_driver": False}
        if address is None:  # a cluster of this machine, started here (and shut down by close)
            os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
            options.update(address="local", include_dashboard=False, object_store_memory=object_store_bytes())
        else:
            _check_reachable(address, tls="_credentials" in init_options)  # a Ray Client's TLS
            options["address"] = address
        options.update(init_options)
        main = threading.current_thread() is threading.main_thread()
        # ray.init sets a SIGTERM handler that exits 1 after a crash report: ours raises an
        # interrupt, and close() (or a failed ray.init) puts the caller's back
        caller = (signal.getsignal(signal.SIGTERM) or signal.SIG_DFL) if main else None
        try:
            with warnings.catch_warnings():  # Ray starts its processes by fork+exec: JAX's
                warnings.filterwarnings("ignore", "os.fork", RuntimeWarning)  # fork warning is moot
                ray.init(**options)
        except BaseException as error:
            if caller is not None:
                signal.signal(signal.SIGTERM, caller)
            if isinstance(error, ConnectionError):
                raise RayUnavailable(f"cannot reach the Ray cluster at {address!r}: {error}") from error
            raise
        self._started = True
        if caller is not None:
            self._caller_sigterm = caller
            signal.signal(signal.SIGTERM, raise_terminated)

    # -- running -------------------------------------------------------------------------
    def run(self, jobs: Sequence[BatchJob], on_progress: ProgressFn | None = None) -> Iterator[tuple[int, BatchOutcome]]:
        """Submits every job, then yields ``(index, outcome)`` as each task finishes."""
        ray = self._ray
        pending: dict[Any, int] = {}
        try:
            for index, job in enumerate(jobs):
                key, family = self._family_ref(job.family)
                advice = ray.put(np.ascontiguousarray(job.advice, np.float32))
                light = dataclasses.replace(job, family=None, advice=None)
                # the family's reference sits in a list so that Ray does not fetch it: a worker
                # that has unpickled this family before does not need it
                pending[self._task.remote(light, key, [family], advice)] = index
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                for ref in ready:
                    index = pending.pop(ref)
                    outcome = self._outcome(ref)
                    if on_progress is not None:
                        on_progress(jobs[index].episodes)
                    yield index, outcome
        finally:  # the caller stopped early (an interrupt, an error): cancel what still runs
            for ref in pending:
                try:
                    ray.cancel(ref)
                except Exception:  # noqa: BLE001 - best effort on the way out
                    pass

    def provenance(self) -> dict:
        """Where the tasks compute: asked of a worker once, by a task with their resources
        and environment (a study checks it before it resumes)."""
        if self._provenance is None:
            self._provenance = self._ray.get(self._probe.remote())
        return self._provenance

    def _family_ref(self, family) -> tuple[str, Any]:
        from ray import cloudpickle

        blob = cloudpickle.dumps(family)
        key = hashlib.sha256(blob).hexdigest()
        if key not in self._families:
            self._families[key] = self._ray.put(blob)
        return key, self._families[key]

    def _outcome(self, ref) -> BatchOutcome:
        ray = self._ray
        try:
            return ray.get(ref)
        except ray.exceptions.RayTaskError as error:  # raised in the task, outside run_job
            return BatchOutcome(None, None, f"the Ray task failed: {_tail(error)}", 0.0)
        except ray.exceptions.RayError as error:  # worker died past its retries, node or object lost
            return BatchOutcome(None, None, f"the Ray task was lost ({type(error).__name__}, "
                                            f"max_retries={self.max_retries}): {_tail(error)}", 0.0)

    def close(self) -> None:
        if self._started:
            self._started = False
            self._families.clear()
            self._ray.shutdown()
        # on the main thread only, as signal.signal asks: a close() elsewhere leaves it to a later one there
        if self._caller_sigterm is not None and threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGTERM, self._caller_sigterm)
            self._caller_sigterm = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# -- in the worker -------------------------------------------------------------------------

_FAMILIES: dict[str, Any] = {}  # this worker's families by digest: one instance each, so the
# trainer and compilation caches (keyed by family) are hit by every later task


def run_batch(job: BatchJob, family_key: str, family_ref: list, advice: np.ndarray) -> BatchOutcome:
    """The Ray task: one job, computed by ``run_job`` as the local executor would."""
    family = _FAMILIES.get(family_key)
    if family is None:
        import ray
        from ray import cloudpickle

        family = _FAMILIES[family_key] = cloudpickle.loads(ray.get(family_ref[0]))
    # advice arrives read-only from the object store; the computation gets its own copy
    return run_job(dataclasses.replace(job, family=family, advice=np.array(advice)))


def worker_provenance() -> dict:
    """The Ray task behind ``RayExecutor.provenance``."""
    from .provenance import current

    return current()


# -- helpers -------------------------------------------------------------------------------


def task_cpus(num_cpus) -> int:
    """``--num-cpus`` checked: a whole number of CPUs, 1 or more (each is one XLA CPU device
    of the task's batch, and a device is not divisible)."""
    try:
        value = float(num_cpus)
    except (TypeError, ValueError):
        value = math.nan
    if not (math.isfinite(value) and value >= 1 and value == int(value)):
        raise ValueError(f"--num-cpus must be a whole number, 1 or more (a Ray task splits its batch over one "
                         f"XLA CPU device per CPU it asks for); got {num_cpus!r}")
    return int(value)


def host_device_count(flags: str) -> int | None:
    """The CPU device count that ``flags`` (XLA_FLAGS) set, None if they set none (the last
    one wins, as in XLA)."""
    try:
        tokens = shlex.split(flags)
    except ValueError:  # unbalanced quotes: XLA splits on blanks
        tokens = flags.split()
    count = None
    for token in tokens:
        name, _, value = token.partition("=")
        if name + "=" == DEVICE_COUNT_FLAG:
            try:
                count = int(value)
            except ValueError:
                raise ValueError(f"XLA_FLAGS: {token!r} is not a device count") from None
    return count


def worker_env(gpus: bool = False, cpus: int = 1) -> dict[str, str]:
    """The environment of the workers of tasks asking for ``cpus`` CPUs: the driver's settings
    that they must share (JAX_PLATFORMS not for GPU tasks: the driver may well be a CPU
    machine), and ``cpus`` XLA CPU devices, over which a CPU task splits its batch
    (``MULTIADVISOR_DEVICES``). ValueError where the driver's settings would make a task use
    more devices than the CPUs it asks for, or more than its worker has."""
    env = {name: os.environ[name] for name in FORWARDED_ENV if name in os.environ}
    # The user's XLA flags, not the driver's device count (one per core of the driver's
    # machine): a worker gets one device per CPU of its task.
    flags = user_xla_flags() or ""
    keep = os.environ.get("MULTIADVISOR_KEEP_XLA_FLAGS") == "1"
    count = host_device_count(flags)
    if count is None and not keep:
        flags = f"{flags} {DEVICE_COUNT_FLAG}{cpus}".strip()
        count = cpus
    if flags:
        env["XLA_FLAGS"] = flags
    else:
        env.pop("XLA_FLAGS", None)
    env[OPT_IN_ENV] = "1"  # and the rest of the package's settings (multiadvisor._xla)
    if gpus:  # the batch goes to the task's GPUs, whatever its CPUs
        env.pop("JAX_PLATFORMS", None)
        return env
    available = 1 if count is None else count
    if "MULTIADVISOR_DEVICES" in os.environ:
        devices = env["MULTIADVISOR_DEVICES"]
        if not devices.isdigit() or int(devices) < 1:
            raise ValueError(f"MULTIADVISOR_DEVICES must be a positive integer, got {devices!r}")
        if int(devices) > cpus:
            raise ValueError(f"MULTIADVISOR_DEVICES={devices} would split each Ray task's batch over more "
                             f"devices than the {cpus} CPU(s) it asks for: pass --num-cpus {devices} or "
                             "lower MULTIADVISOR_DEVICES")
        if int(devices) > available:
            raise ValueError(f"MULTIADVISOR_DEVICES={devices}, but the workers' XLA_FLAGS make {available} "
                             "CPU device(s)")
    else:
        env["MULTIADVISOR_DEVICES"] = str(min(cpus, available))
    return env


def object_store_bytes(want: int = 512 * MIB, floor: int = 80 * MIB) -> int:
    """The object store of a cluster started on this machine: modest (advice tables and
    agent states are small), and at most half of the free /dev/shm when that is small."""
    try:
        stat = os.statvfs("/dev/shm")
        free = stat.f_bavail * stat.f_frsize
    except OSError:
        return want
    return int(max(floor, min(want, free // 2))) if free else want


def _tail(error: BaseException, lines: int = 20) -> str:
    text = str(error).strip().splitlines()
    return "\n".join(text[-lines:])
