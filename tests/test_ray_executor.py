"""The Ray executor on a local Ray cluster (num_cpus=2): the local executor's episode rows,
whatever the batch size and the CPUs a task asks for; a task runs on as many XLA devices as
it asks for CPUs; a worker killed mid-study; a run failing for its own reason; the command
line; the message without Ray."""

import importlib.util
import os
import pathlib
import re
import signal
import sqlite3
import sys
import threading
import time

import pytest

from multiadvisor.cli import main
from multiadvisor.experiments.definitions import FIGURES, PROFILES
from multiadvisor.experiments.runner import StudyRunner, plan_pool

sys.path.insert(0, str(pathlib.Path(__file__).parent))
from test_study import _episode_rows, _run_keys  # noqa: E402

SMOKE = PROFILES["smoke"]
needs_ray = pytest.mark.skipif(importlib.util.find_spec("ray") is None,
                               reason="Ray is not installed (pip install 'multiadvisor[ray]')")


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The smoke fig3 study (pool of 6 + 8 advised runs) on the local executor."""
    db = tmp_path_factory.mktemp("local") / "results.sqlite"
    with StudyRunner(db, "smoke", seed=0, progress=False) as runner:
        runner.run("fig3")
    return db


@pytest.fixture(scope="module")
def ray_executor():
    """One local Ray cluster of 2 CPUs for the whole file, started (and shut down) by the executor."""
    import ray

    from multiadvisor.experiments.ray_executor import RayExecutor

    assert not ray.is_initialized()
    before = signal.getsignal(signal.SIGTERM)
    executor = RayExecutor(init_options={"num_cpus": 2})
    assert ray.cluster_resources()["CPU"] == 2
    yield executor
    executor.close()
    assert not ray.is_initialized()
    assert signal.getsignal(signal.SIGTERM) is before  # the caller's SIGTERM handler, put back


def _statuses(db):
    with sqlite3.connect(db) as conn:
        return conn.execute("SELECT r.run_key, r.status, r.error FROM runs r ORDER BY r.run_key").fetchall()


@needs_ray
def test_ray_gives_the_local_rows_whatever_the_parallel_agents(reference, ray_executor, tmp_path):
    db = tmp_path / "ray.sqlite"
    with StudyRunner(db, "smoke", seed=0, progress=False, parallel_agents=3, executor=ray_executor) as runner:
        runner.run("fig3")  # batches of 3 here, of 8 on the local side
    assert _run_keys(db) == _run_keys(reference)
    assert len(_run_keys(db)) == SMOKE.pool_size + SMOKE.runs_per_curve * len(FIGURES["fig3"])
    assert _episode_rows(db) == _episode_rows(reference)  # bit for bit: the tabular backend
    # each run records the worker's provenance: here the same numerics as this process
    from multiadvisor.experiments import provenance
    from multiadvisor.experiments.store import ResultsStore

    with ResultsStore.open_existing(db) as store:
        recorded = [store.provenances()[r["provenance_id"]] for r in store.runs()]
    for here in (ray_executor.provenance(), provenance.current()):
        here = provenance.for_runs(here, fixed_shape=False, neural=False)  # as a tabular study compares
        assert all(provenance.differences(p, here) == [] for p in recorded)
    # tabular runs record neither the neural fixed shape nor oneDNN's level (their numbers
    # depend on neither)
    assert all(provenance.SHAPE_SETTING not in p["jax_config_json"] for p in recorded)
    assert all(provenance.ISA_SETTING not in p["jax_config_json"] for p in recorded)


@needs_ray
@pytest.mark.parametrize("cpus", [1, 2])
def test_a_task_runs_on_as_many_devices_as_it_asks_for_cpus(reference, ray_executor, cpus, tmp_path):
    from multiadvisor.experiments.ray_executor import RayExecutor
    from multiadvisor.experiments.store import ResultsStore

    executor = RayExecutor(num_cpus=cpus)  # in the fixture's session (2 CPUs)
    db = tmp_path / "pool.sqlite"
    with StudyRunner(db, "smoke", seed=0, progress=False, executor=executor) as runner:
        runner.run_pool()  # one task of 6 agents: on 2 devices, 3 each
    with ResultsStore.open_existing(db) as store:
        counts = {store.provenances()[r["provenance_id"]]["device_count"] for r in store.runs()}
    assert counts == {cpus}
    assert executor.provenance()["device_count"] == cpus
    pool = [row for row in _episode_rows(reference) if row[0] == "pool"]
    assert len(pool) == SMOKE.pool_size * SMOKE.pool_episodes
    assert _episode_rows(db) == pool  # the device split changes no tabular number


@needs_ray
def test_study_command_on_ray(reference, ray_executor, tmp_path):
    db = tmp_path / "cli.sqlite"
    code = main(["study", "fig3", "--profile", "smoke", "--executor", "ray", "--max-retries", "2", "--db", str(db),
                 "--out", str(tmp_path / "out"), "--no-progress", "--no-report"])
    assert code == 0
    assert _episode_rows(db) == _episode_rows(reference)
    import ray

    assert ray.is_initialized()  # it used the session it found, and left it running


def _parent(pid):
    stat = pathlib.Path(f"/proc/{pid}/stat").read_text()
    return int(stat.rsplit(")", 1)[1].split()[1])


def _ours(pid):
    """Whether ``pid`` descends from this process (the workers of the cluster it started)."""
    try:
        while pid > 1:
            pid = _parent(pid)
            if pid == os.getpid():
                return True
    except (OSError, ValueError, IndexError):
        pass
    return False


def _running_task_pids():
    """Our Ray workers executing run_batch now (a busy worker's title is 'ray::run_batch')."""
    pids = []
    for entry in pathlib.Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                title = (entry / "cmdline").read_bytes()
            except OSError:
                continue
            if title.startswith(b"ray::run_batch") and _ours(int(entry.name)):
                pids.append(int(entry.name))
    return pids


@needs_ray
@pytest.mark.skipif(not pathlib.Path("/proc/self/cmdline").exists(), reason="finds Ray workers through /proc")
def test_killed_worker_is_retried_and_every_run_lands_once(reference, ray_executor, tmp_path):
    db = tmp_path / "killed.sqlite"
    failure = []

    def study():
        try:  # one run a task: 14 tasks, so the kill surely finds one running
            with StudyRunner(db, "smoke", seed=0, progress=False, parallel_agents=1, executor=ray_executor) as runner:
                runner.run("fig3")
        except BaseException as error:  # noqa: BLE001 - reported by the test
            failure.append(error)

    thread = threading.Thread(target=study)
    thread.start()
    killed, seen = None, set()
    deadline = time.time() + 120
    while killed is None and thread.is_alive() and time.time() < deadline:
        busy = set(_running_task_pids())
        busy, seen = busy & seen, busy  # busy in two polls in a row: in a task, not leaving one
        for pid in busy:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                continue
            killed = pid
            break
        time.sleep(0.02)
    still_running = thread.is_alive()
    thread.join(240)
    assert not thread.is_alive() and not failure, failure
    assert killed is not None and still_running, "no worker was killed while the study ran"
    assert not pathlib.Path(f"/proc/{killed}").exists()
    statuses = _statuses(db)
    assert {status for _, status, _ in statuses} == {"done"}
    assert _run_keys(db) == _run_keys(reference)  # every planned run, each exactly once
    assert _episode_rows(db) == _episode_rows(reference)


@needs_ray
def test_run_failing_for_its_own_reason_is_recorded_failed(ray_executor, tmp_path):
    from multiadvisor.families.five_rooms import FiveRoomsFamily

    bad = plan_pool(SMOKE, seed=3)[2]

    class FlakyFiveRooms(FiveRoomsFamily):  # local class: Ray pickles it by value
        name = "flaky_five_rooms"

        def params(self, member):
            if member == bad.member:
                raise RuntimeError(f"member {member} fails on purpose")
            return super().params(member)

    db = tmp_path / "flaky.sqlite"
    with StudyRunner(db, "smoke", seed=3, progress=False, family=FlakyFiveRooms(), executor=ray_executor) as runner:
        runner.run_pool()  # one batch of 6 fails; rerun one by one, only the bad run fails
    statuses = {key: (status, error) for key, status, error in _statuses(db)}
    assert len(statuses) == SMOKE.pool_size
    assert statuses.pop(bad.run_key)[0] == "failed"
    assert {status for status, _ in statuses.values()} == {"done"}
    with sqlite3.connect(db) as conn:
        (error,) = conn.execute("SELECT error FROM runs WHERE run_key = ?", (bad.run_key,)).fetchone()
    assert f"member {bad.member} fails on purpose" in error


def test_without_ray_the_message_says_how_to_install(monkeypatch, tmp_path, capsys):
    from multiadvisor.experiments.executor_choice import make_executor

    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed
    with pytest.raises(ValueError, match=r"pip install 'multiadvisor\[ray\]'"):
        make_executor("ray", address="auto")
    db = tmp_path / "nothing.sqlite"
    assert main(["study", "fig3", "--profile", "smoke", "--executor", "ray", "--db", str(db), "--no-progress"]) == 2
    assert "--executor ray needs Ray: pip install 'multiadvisor[ray]'" in capsys.readouterr().err
    assert not db.exists()


def test_ray_options_are_checked(monkeypatch):
    from multiadvisor.experiments.executor_choice import make_executor

    from multiadvisor.experiments.ray_executor import RayExecutor

    with pytest.raises(ValueError, match="--executor ray"):
        make_executor("local", max_retries=2)
    for bad in (0, 0.5, 1.5, -2, float("nan"), float("inf"), "two"):  # checked before Ray is needed
        with pytest.raises(ValueError, match=r"--num-cpus must be a whole number, 1 or more"):
            RayExecutor(num_cpus=bad)
    monkeypatch.setenv("MULTIADVISOR_DEVICES", "4")
    with pytest.raises(ValueError, match=r"MULTIADVISOR_DEVICES=4 .* more devices than the 2 CPU\(s\)"):
        RayExecutor(num_cpus=2)


def test_ray_retry_and_gpu_options_are_checked():
    from multiadvisor.experiments.ray_executor import RayExecutor

    with pytest.raises(ValueError, match="--max-retries"):  # checked before Ray is needed
        RayExecutor(max_retries=-1)
    for bad in (-1, float("inf"), float("nan")):
        with pytest.raises(ValueError, match=r"--num-gpus must be 0 or more \(and finite\)"):
            RayExecutor(num_gpus=bad)


def test_worker_env_forwards_jax_settings(monkeypatch):
    from multiadvisor.experiments.ray_executor import worker_env

    from multiadvisor import _xla

    monkeypatch.setenv("JAX_PLATFORMS", "cpu")
    monkeypatch.setenv("MULTIADVISOR_DEVICES", "1")
    # The user's flags reach the workers; the driver's device count (one per core of the
    # driver's machine) does not: each worker opts in and counts its own cores.
    ours = "--xla_dump_to=/tmp/dump --xla_force_host_platform_device_count=2"
    monkeypatch.setattr(_xla, "_APPLIED", {"user": "--xla_dump_to=/tmp/dump", "ours": ours})
    monkeypatch.setenv("XLA_FLAGS", ours)
    assert worker_env()["JAX_PLATFORMS"] == "cpu"
    assert worker_env(cpus=2)["MULTIADVISOR_DEVICES"] == "1"  # fewer devices than CPUs: the user's choice
    assert worker_env()["XLA_FLAGS"] == "--xla_dump_to=/tmp/dump --xla_force_host_platform_device_count=1"
    assert worker_env()["MULTIADVISOR_USE_ALL_CORES"] == "1"
    monkeypatch.setattr(_xla, "_APPLIED", {"user": None, "ours": ours})
    assert worker_env(cpus=3)["XLA_FLAGS"] == "--xla_force_host_platform_device_count=3"
    monkeypatch.setattr(_xla, "_APPLIED", {})  # a driver that never opted in: its flags are the user's
    monkeypatch.setenv("XLA_FLAGS", "--xla_dump_to=/elsewhere")
    assert worker_env()["XLA_FLAGS"] == "--xla_dump_to=/elsewhere --xla_force_host_platform_device_count=1"
    assert "JAX_PLATFORMS" not in worker_env(gpus=True)  # GPU tasks pick their own platform


def test_worker_env_gives_a_task_one_device_per_cpu(monkeypatch):
    from multiadvisor.experiments.ray_executor import worker_env

    from multiadvisor import _xla

    monkeypatch.setattr(_xla, "_APPLIED", {})
    for name in ("XLA_FLAGS", "MULTIADVISOR_DEVICES", "MULTIADVISOR_KEEP_XLA_FLAGS"):
        monkeypatch.delenv(name, raising=False)
    for cpus in (1, 2, 5):
        env = worker_env(cpus=cpus)
        assert env["XLA_FLAGS"] == f"--xla_force_host_platform_device_count={cpus}"
        assert env["MULTIADVISOR_DEVICES"] == str(cpus)
    gpu = worker_env(gpus=True, cpus=2)  # the batch goes to the task's GPUs
    assert "MULTIADVISOR_DEVICES" not in gpu
    # a device count the user set is kept: a task uses at most its CPUs' worth of it, and
    # a count below them is an error here rather than in every worker
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=8")
    assert worker_env(cpus=2)["MULTIADVISOR_DEVICES"] == "2"
    assert worker_env(cpus=2)["XLA_FLAGS"] == "--xla_force_host_platform_device_count=8"
    monkeypatch.setenv("MULTIADVISOR_DEVICES", "4")
    with pytest.raises(ValueError, match="pass --num-cpus 4 or lower MULTIADVISOR_DEVICES"):
        worker_env(cpus=2)
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
    with pytest.raises(ValueError, match="the workers' XLA_FLAGS make 2 CPU device"):
        worker_env(cpus=4)
    monkeypatch.delenv("MULTIADVISOR_DEVICES")
    # MULTIADVISOR_KEEP_XLA_FLAGS=1: the user's flags as they are (one device without a count)
    monkeypatch.setenv("MULTIADVISOR_KEEP_XLA_FLAGS", "1")
    monkeypatch.delenv("XLA_FLAGS")
    env = worker_env(cpus=2)
    assert "XLA_FLAGS" not in env and env["MULTIADVISOR_DEVICES"] == "1"


def test_study_command_refuses_a_bad_num_cpus(tmp_path, capsys):
    db = tmp_path / "nothing.sqlite"
    code = main(["study", "fig3", "--profile", "smoke", "--executor", "ray", "--num-cpus", "0.5", "--db", str(db),
                 "--no-progress"])
    assert code == 2
    assert "--num-cpus must be a whole number, 1 or more" in capsys.readouterr().err
    assert not db.exists()


def test_an_address_that_answers_but_not_as_a_ray_cluster_is_refused(monkeypatch):
    """A port where something accepts and stays silent made ray.init wait for some twenty
    minutes; one that answers in another protocol is refused too. One that sends an HTTP/2
    SETTINGS frame first, as both ports of a Ray head do, is let through to Ray."""
    import socket
    import threading

    from multiadvisor.experiments.ray_executor import HTTP2_PREFACE, RayUnavailable, _check_reachable

    received: list[bytes] = []

    def serve(reply: bytes | None, *more: bytes, pause: float = 0.0) -> str:
        """A server that answers the preface with ``reply``, then each of ``more`` ``pause`` s apart."""
        server = socket.socket()
        server.bind(("127.0.0.1", 0))
        server.listen(4)

        def answer():
            conn, _ = server.accept()
            with conn, server:
                try:
                    if reply is not None:
                        received.append(conn.recv(len(HTTP2_PREFACE)))
                        for k, chunk in enumerate((reply, *more)):
                            time.sleep(pause if k else 0.0)
                            conn.sendall(chunk)
                    conn.recv(1)  # held open until the client closes
                except (ConnectionResetError, BrokenPipeError):  # closed by the client, our reply unread
                    pass

        threading.Thread(target=answer, daemon=True).start()
        return f"127.0.0.1:{server.getsockname()[1]}"

    settings = bytes(2) + b"\x18\x04" + bytes(5) + bytes(24)  # a SETTINGS frame of 24 bytes, as Ray's GCS sends
    _check_reachable(serve(settings), timeout_s=2)
    _check_reachable("ray://" + serve(settings), timeout_s=2)
    _check_reachable(serve(settings[:4], settings[4:], pause=0.1), timeout_s=2)  # the header in two reads
    on_stream_1 = settings[:5] + b"\x00\x00\x00\x01" + settings[9:]
    trickled = [settings[k:k + 1] for k in range(9)]  # a byte each 0.2 s: past the one deadline of 0.5 s
    for reply, more in ((None, ()), (b"HTTP/1.1 400 Bad Request\r\n\r\n", ()), (on_stream_1, ()),
                        (bytes(2) + b"\x08\x06" + bytes(5) + bytes(8), ()), (trickled[0], trickled[1:])):
        address = serve(reply, *more, pause=0.2)  # silent; HTTP/1.1; SETTINGS on a stream; a PING; too slow
        started = time.perf_counter()
        with pytest.raises(RayUnavailable, match=f"at '{re.escape(address)}': {re.escape(address)} answers, but sends "
                                                 r"no gRPC reply within 0.5 s: not a Ray head's port"):
            _check_reachable(address, timeout_s=0.5)
        assert time.perf_counter() - started < 1.5
    assert received and all(got == HTTP2_PREFACE for got in received)
    _check_reachable(serve(None), timeout_s=0.5, tls=True)  # a TLS handshake comes first: the connection alone
    monkeypatch.setenv("RAY_USE_TLS", "1")
    _check_reachable(serve(None), timeout_s=0.5)


def test_the_callers_sigterm_handler_is_back_after_close_and_after_a_failed_start():
    """The executor's SIGTERM handler (an interrupt, where ray.init's exits 1) is in place
    while it holds the Ray session it started; close() puts the caller's back, and so does a
    ray.init that fails after setting a handler of its own. A fake Ray stands in for the real."""
    from multiadvisor.experiments.executors import raise_terminated
    from multiadvisor.experiments.ray_executor import RayExecutor, RayUnavailable

    class FakeRay:
        fail = False

        def init(self, **options):
            signal.signal(signal.SIGTERM, lambda signum, frame: None)  # as ray.init sets its own first
            if self.fail:
                raise ConnectionError("no cluster there")

        def shutdown(self):
            pass

    def executor(fake):
        made = RayExecutor.__new__(RayExecutor)  # without Ray: only its start and close are at stake
        made._ray, made._started, made._caller_sigterm, made._families = fake, False, None, {}
        return made

    caller = lambda signum, frame: None  # noqa: E731
    before = signal.signal(signal.SIGTERM, caller)
    try:
        started = executor(FakeRay())
        started._init(None, {})
        assert signal.getsignal(signal.SIGTERM) is raise_terminated
        started.close()
        assert signal.getsignal(signal.SIGTERM) is caller
        failing = FakeRay()
        failing.fail = True
        with pytest.raises(RayUnavailable, match="cannot reach the Ray cluster at None: no cluster there"):
            executor(failing)._init(None, {})
        assert signal.getsignal(signal.SIGTERM) is caller
    finally:
        signal.signal(signal.SIGTERM, before)


@needs_ray
def test_resources_no_node_has_and_an_address_where_nothing_answers_are_refused(ray_executor):
    """A task asking for more than any node has waited for ever without a word; an address of
    this machine where nothing listens made ray.init wait for minutes."""
    from multiadvisor.experiments.ray_executor import RayExecutor, RayUnavailable, _check_reachable

    for options, asked in (({"num_cpus": 3}, "the 3 CPU(s)"), ({"num_gpus": 1}, "the 1 CPU(s) and 1 GPU(s)")):
        with pytest.raises(ValueError, match=f"no node of the Ray cluster has {re.escape(asked)} that each task asks "
                                             r"for \(--num-cpus, --num-gpus\): its nodes have 2 CPUs, 0 GPUs"):
            RayExecutor(**options)  # in the fixture's session (2 CPUs, no GPU), left running
    assert RayExecutor(num_cpus=2).num_cpus == 2
    from multiadvisor.experiments.executors import raise_terminated

    assert signal.getsignal(signal.SIGTERM) is raise_terminated  # the fixture's executor started Ray here
    started = time.perf_counter()
    for address in ("127.0.0.1:1", "ray://127.0.0.1:1"):
        with pytest.raises(RayUnavailable, match=f"cannot reach the Ray cluster at '{re.escape(address)}': nothing "
                                                 "answers at 127.0.0.1:1"):
            _check_reachable(address)
    assert time.perf_counter() - started < 10
    _check_reachable("auto")  # left to Ray
