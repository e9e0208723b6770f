"""Provenance of runs: recorded with each run, compared when a study resumes, reported."""

from __future__ import annotations

import json
import os
import shutil
import sqlite3

import jax
import numpy as np
import pytest

from multiadvisor.cli import main
from multiadvisor.experiments import provenance
from multiadvisor.experiments.executors import LocalExecutor
from multiadvisor.experiments.runner import StudyRunner
from multiadvisor.experiments.store import PROVENANCE_FIELDS, ResultsStore


def _episode_rows(db):
    with sqlite3.connect(db) as conn:
        return conn.execute(
            "SELECT s.name, r.run_key, e.idx, e.return, e.length, e.bumps FROM episodes e JOIN runs r "
            "ON r.id = e.run_id JOIN studies s ON s.id = r.study_id ORDER BY s.name, r.run_key, e.idx").fetchall()


@pytest.fixture(scope="module")
def fig3_store(tmp_path_factory):
    folder = tmp_path_factory.mktemp("prov")
    db = folder / "results.sqlite"
    with StudyRunner(db, "smoke", seed=0, progress=False) as runner:
        runner.run("fig3")
    return db


@pytest.fixture
def copy(fig3_store, tmp_path):
    """A copy of the smoke store (agents folder included) to change."""
    db = tmp_path / fig3_store.name
    shutil.copy(fig3_store, db)
    shutil.copytree(fig3_store.parent / f"{fig3_store.stem}-agents", tmp_path / f"{fig3_store.stem}-agents")
    return db


def _sql(db, *statements):
    conn = sqlite3.connect(db)
    conn.execute("PRAGMA foreign_keys = ON")
    for statement in statements:
        conn.execute(statement)
    conn.commit()
    conn.close()


DROP_TWO_FIG3_RUNS = ("DELETE FROM runs WHERE id IN (SELECT r.id FROM runs r JOIN studies s ON s.id = r.study_id "
                      "WHERE s.name = 'fig3' ORDER BY r.id DESC LIMIT 2)")


def _count(db):
    with sqlite3.connect(db) as conn:
        return conn.execute("SELECT COUNT(*) FROM runs").fetchone()[0]


def _study(db, *extra):
    return main(["study", "fig3", "--profile", "smoke", "--db", str(db), "--out", str(db.parent / "out"),
                 "--no-progress", *extra])


def test_numerics_flags_drop_the_device_count_and_dumps_and_keep_the_last_value():
    flags = ("--xla_force_host_platform_device_count=2 --xla_cpu_foo=1 --xla_dump_to=/tmp/x "
             "--xla_cpu_foo=3 --xla_bar")
    assert provenance.numerics_flags(flags) == "--xla_bar --xla_cpu_foo=3"
    assert provenance.numerics_flags("") == ""


def test_current_provenance_describes_this_process():
    here = provenance.current()
    assert set(here) == set(PROVENANCE_FIELDS)
    assert here["jax"] == jax.__version__ and here["numpy"] == np.__version__
    assert here["platform"] == jax.devices()[0].platform and here["device_count"] == len(jax.devices())
    if here["platform"] == "cpu":
        import platform

        assert here["device"].endswith(f"({platform.machine()})")
    assert "device_count" not in here["xla_flags"]
    assert here["jax_config_json"]["jax_enable_x64"] is False
    if here["platform"] == "cpu":  # the CPU's family and model: one name covers other chips
        cpu = here["jax_config_json"][provenance.CPU_SETTING]
        assert cpu == provenance.cpu_family_model() and cpu
        try:
            info = open("/proc/cpuinfo").read()
        except OSError:
            info = ""
        if "cpu family" in info:
            family = next(line.split(":")[1].strip() for line in info.splitlines() if line.startswith("cpu family"))
            assert f"family {family} model " in cpu
        import platform

        info = open("/proc/cpuinfo").read() if os.path.exists("/proc/cpuinfo") else ""
        flags = set(next((line.split(":", 1)[1].split() for line in info.splitlines() if line.startswith("flags")), []))
        if platform.machine() == "x86_64" and {"avx2", "fma"} <= flags:  # the suite's settings: oneDNN at AVX2
            assert here["jax_config_json"][provenance.ISA_SETTING] == "AVX2"
        chip = f"{cpu} (another chip)"
        native = {**here, "jax_config_json": {**here["jax_config_json"], provenance.ISA_SETTING: "native"}}
        other = {**native, "jax_config_json": {**native["jax_config_json"], provenance.CPU_SETTING: chip}}
        assert provenance.differences(other, native) == [
            f"settings: recorded {{'cpu_family_model': {chip!r}}}, here {{'cpu_family_model': {cpu!r}}}"]
    # what a resume state records of the process: the numerics fields, flat, without NumPy
    # (it draws plans, not a run's numbers) and without the batch shape for one agent alone
    carried = provenance.carry_numerics(fixed_shape=False, neural=True)
    assert carried["device"] == here["device"] and carried["jaxlib"] == here["jaxlib"]
    assert "numpy" not in carried and provenance.SHAPE_SETTING not in carried
    if here["platform"] == "cpu":  # oneDNN's level for neural runs only
        assert carried[provenance.ISA_SETTING] == here["jax_config_json"][provenance.ISA_SETTING]
        assert provenance.ISA_SETTING not in provenance.carry_numerics(fixed_shape=False, neural=False)
    assert {k: carried[k] for k in provenance.JAX_SETTINGS} == {k: here["jax_config_json"][k] for k in provenance.JAX_SETTINGS}
    if provenance.SHAPE_SETTING in here["jax_config_json"]:
        assert provenance.carry_numerics(fixed_shape=True, neural=True)[provenance.SHAPE_SETTING] == \
            here["jax_config_json"][provenance.SHAPE_SETTING]


def test_onednn_level_is_the_highest_the_cap_allows_and_the_cpu_has():
    avx2 = {"sse4_2", "avx", "avx2", "fma"}
    avx512 = avx2 | {"avx512f", "avx512bw", "avx512vl", "avx512dq"}
    off = "--xla_cpu_experimental_ynn_fusion_type= --xla_force_host_platform_device_count=2"  # oneDNN computes

    def level(cap, flags, machine="x86_64", xla_flags=off):
        return provenance.onednn_isa(cap, flags, machine, xla_flags)

    assert level("AVX2", avx2) == "AVX2" and level("avx2", avx512) == "AVX2"  # oneDNN upper-cases it
    assert level(" AVX2 ", avx512) == " AVX2 "  # and trims nothing: a cap it does not know, as set
    assert level("AVX512_CORE", avx512) == "AVX512_CORE" and level("AVX512_CORE", avx2) == "AVX2"
    assert level("ALL", avx512) == level("", avx512) == "AVX512_CORE"  # no cap: the CPU's own
    assert level("", avx2) == "AVX2"
    assert level("AVX2", {"sse4_2", "avx", "avx2"}) == "native"  # no FMA
    assert level("SSE41", avx512) == "SSE41" and level("avx2_vnni", avx512) == "AVX2_VNNI"  # as set
    assert level("AVX2", avx2, machine="aarch64") == "native"
    # XLA's library fusions on (its default): its matrix products are not oneDNN's
    assert level("AVX2", avx2, xla_flags="") == "native"
    assert level("AVX2", avx2, xla_flags=off + " --xla_cpu_experimental_ynn_fusion_type=default") == "native"


def _cpu_settings(cpu, isa=None):
    settings = {"jax_enable_x64": False, provenance.CPU_SETTING: cpu}
    return {"platform": "cpu", "device": f"{cpu.split()[0]} CPU (x86_64)",
            "jax_config_json": settings if isa is None else {**settings, provenance.ISA_SETTING: isa}}


def test_the_onednn_level_is_compared_beside_the_cpu_model():
    zen2, xeon = "AuthenticAMD family 23 model 49", "GenuineIntel family 6 model 143"
    assert provenance.differences(_cpu_settings(xeon, "AVX2"), _cpu_settings(xeon, "AVX2")) == []
    assert provenance.differences(_cpu_settings(xeon, "AVX512_CORE"), _cpu_settings(xeon, "AVX2")) == [
        "settings: recorded {'onednn_isa': 'AVX512_CORE'}, here {'onednn_isa': 'AVX2'}"]
    # one level on two CPU models: still the models' difference (shown equal for three CPUs only)
    assert provenance.differences(_cpu_settings(zen2, "AVX2"), _cpu_settings(xeon, "AVX2")) == [
        "device: recorded 'AuthenticAMD CPU (x86_64)', here 'GenuineIntel CPU (x86_64)'",
        f"settings: recorded {{'cpu_family_model': {zen2!r}}}, here {{'cpu_family_model': {xeon!r}}}"]
    # a neural CPU run recorded without the level: AVX2 on a CPU without AVX-512, else native
    assert provenance.differences(_cpu_settings(zen2), _cpu_settings(zen2, "AVX2")) == []
    assert provenance.differences(_cpu_settings(zen2, "AVX2"), _cpu_settings(zen2)) == []
    for level in ("AVX512_CORE", "native", "SSE41"):  # elsewhere: equal to no level recorded now
        assert provenance.differences(_cpu_settings(xeon), _cpu_settings(xeon, level)) == [
            f"settings: recorded {{'onednn_isa': 'unrecorded'}}, here {{'onednn_isa': {level!r}}}"]
    older = {**_cpu_settings(xeon), "jax_config_json": {}}  # recorded before the CPU's model too
    assert provenance.differences(older, _cpu_settings(xeon, "AVX2")) == [
        "settings: recorded {'onednn_isa': 'unrecorded'}, here {'onednn_isa': 'AVX2'}"]
    gpu = {"platform": "gpu", "device": "H100", "jax_config_json": {"jax_enable_x64": False}}
    assert provenance.differences(gpu, {**gpu, "jax_config_json": {"jax_enable_x64": False}}) == []


def test_every_run_records_the_provenance_it_was_computed_with(fig3_store):
    here = provenance.for_runs(provenance.current(), fixed_shape=False, neural=False)  # tabular: no shape, no oneDNN level
    with ResultsStore.open_existing(fig3_store) as store:
        runs = store.runs(status=None)
        table = store.provenances()
    assert len(runs) == 14 and {r["provenance_id"] for r in runs} == {1}
    assert table[1] == {**{f: here[f] for f in PROVENANCE_FIELDS}, "id": 1, "created_at": table[1]["created_at"]}


def test_resuming_under_other_numerics_is_refused_unless_allowed(copy, capsys):
    _sql(copy, "UPDATE provenance SET jax = '0.0.1', xla_flags = '--xla_other=1'", DROP_TWO_FIG3_RUNS)
    before = _count(copy)
    assert _study(copy, "--no-report") == 2
    err = capsys.readouterr().err
    assert "jax: recorded '0.0.1', here" in err and "XLA flags: recorded '--xla_other=1'" in err
    assert "--allow-mixed" in err and "12 runs" in err
    assert _count(copy) == before  # refused before anything was computed
    # a new study advised by that pool is refused too: its advisors have the other numerics
    assert main(["study", "fig5", "--profile", "smoke", "--db", str(copy), "--no-progress", "--no-report"]) == 2
    assert "study 'fig5'" in capsys.readouterr().err and _count(copy) == before

    assert _study(copy, "--allow-mixed") == 0
    assert _count(copy) == before + 2
    report = json.loads((copy.parent / "out" / "report.json").read_text())
    marks = {s["name"]: s["mixed"] for s in report["provenance"]["studies"]}
    assert marks == {"pool": False, "fig3": True} and report["provenance"]["mixed"]
    assert sorted(report["provenance"]["provenances"]) == ["1", "2"]
    assert report["provenance"]["provenances"]["1"]["jax"] == "0.0.1"
    text = (copy.parent / "out" / "report.md").read_text()
    assert "**mixed numerics** in fig3" in text and "## Provenance" in text


def test_runs_of_unknown_provenance_are_compatible_and_reported(copy, fig3_store):
    reference = _episode_rows(fig3_store)
    _sql(copy, "UPDATE runs SET provenance_id = NULL", "DELETE FROM provenance", DROP_TWO_FIG3_RUNS)
    assert _study(copy) == 0
    assert _episode_rows(copy) == reference  # the two runs again, bit for bit
    report = json.loads((copy.parent / "out" / "report.json").read_text())
    fig3 = next(s for s in report["provenance"]["studies"] if s["name"] == "fig3")
    assert fig3 == {**fig3, "mixed": False, "runs": {"1": 2, "unknown": 6}}
    assert "6 runs of unknown provenance" in (copy.parent / "out" / "report.md").read_text()


def test_a_batch_computed_with_other_numerics_is_not_recorded(tmp_path):
    class OtherWorker(LocalExecutor):  # a worker unlike the one the study was checked against
        def run(self, jobs, on_progress=None):
            for index, outcome in super().run(jobs, on_progress):
                outcome.provenance = {**outcome.provenance, "jaxlib": "9.9.9"}
                yield index, outcome

    db = tmp_path / "worker.sqlite"
    with StudyRunner(db, "smoke", seed=3, progress=False, executor=OtherWorker()) as runner:
        with pytest.raises(ValueError, match="jaxlib: recorded .*, here '9.9.9'"):
            runner.run_pool()
    assert _count(db) == 0
    with StudyRunner(db, "smoke", seed=3, progress=False, executor=OtherWorker(), allow_mixed=True) as runner:
        runner.run_pool()
    with ResultsStore.open_existing(db) as store:
        assert {p["jaxlib"] for p in store.provenances().values()} == {"9.9.9"}


def test_the_neural_fixed_shape_is_compared_for_neural_batches_only(tmp_path, monkeypatch):
    """A batched neural run's roundings follow devices x vmap width (``neural_shape``): a
    neural study records and compares it, a tabular one neither; a provenance recorded
    without it is compatible with any shape."""
    monkeypatch.setenv("MULTIADVISOR_DEVICES", "1")
    monkeypatch.setenv("MULTIADVISOR_AGENT_GROUP", "8")
    with StudyRunner(tmp_path / "n.sqlite", "smoke", backend="neural", progress=False) as runner:
        neural = runner.provenance()
    with StudyRunner(tmp_path / "t.sqlite", "smoke", progress=False) as runner:
        tabular = runner.provenance()
    assert neural["jax_config_json"][provenance.SHAPE_SETTING] == "1x8"
    assert provenance.SHAPE_SETTING not in tabular["jax_config_json"]
    if neural["platform"] == "cpu":  # oneDNN's level: neural runs only
        assert neural["jax_config_json"][provenance.ISA_SETTING] == provenance.onednn_isa()
        assert provenance.ISA_SETTING not in tabular["jax_config_json"]
    monkeypatch.setenv("MULTIADVISOR_AGENT_GROUP", "4")  # read afresh: an environment setting
    here = provenance.current()
    assert here["jax_config_json"][provenance.SHAPE_SETTING] == "1x4"
    assert provenance.differences(neural, here) == ["settings: recorded {'neural_shape': '1x8'}, here "
                                                    "{'neural_shape': '1x4'}"]
    error = provenance.mixing_error("study 'fig3'", [(neural, 5)], here)
    assert "5 runs recorded with other numerics" in error and "MULTIADVISOR_AGENT_GROUP" in error
    # recorded before the shape was kept: compared on everything else only
    settings = {k: v for k, v in here["jax_config_json"].items() if k != provenance.SHAPE_SETTING}
    old = {**here, "jax_config_json": settings}
    assert provenance.mixing_error("study 'fig3'", [(old, 5)], here) is None
    assert provenance.differences(here, {**old, "jaxlib": "0.0"}) == [
        f"jaxlib: recorded {here['jaxlib']!r}, here '0.0'"]
    # tables record neither the shape nor oneDNN's level
    assert provenance.ISA_SETTING not in tabular["jax_config_json"]
    assert provenance.mixing_error("study 'fig3'", [(tabular, 5)],
                                   provenance.for_runs(here, fixed_shape=False, neural=False)) is None
    # settings that make no batch (a bad MULTIADVISOR_AGENT_GROUP) leave the shape unrecorded
    monkeypatch.setenv("MULTIADVISOR_AGENT_GROUP", "-3")
    assert provenance.SHAPE_SETTING not in provenance.current()["jax_config_json"]


def test_the_report_marks_a_study_mixed_only_where_two_of_its_provenances_differ():
    """``summary`` compares a study's provenances pairwise: one recorded before the neural
    shape was kept (no ``neural_shape``) is compatible with each shape, two shapes are not."""
    here = provenance.current()
    settings = {k: v for k, v in here["jax_config_json"].items() if k != provenance.SHAPE_SETTING}
    old = {**here, "jax_config_json": settings}
    wide = {**here, "jax_config_json": {**settings, provenance.SHAPE_SETTING: "2x4"}}
    narrow = {**here, "jax_config_json": {**settings, provenance.SHAPE_SETTING: "1x8"}}

    class Store:  # the two reads summary makes of a results store
        def provenances(self):
            return {1: old, 2: wide, 3: narrow}

        def runs(self, status):
            placed = [(1, 1), (1, 2), (2, 1), (2, 2), (2, 3)]  # (study, provenance)
            return [{"id": k, "study_id": s, "provenance_id": p, "advisor_ids_json": []} for k, (s, p) in enumerate(placed)]

    studies = [{"id": i, "name": f"s{i}", "profile": "neural", "family": "five_rooms", "seed": 0} for i in (1, 2)]
    data = provenance.summary(Store(), studies)
    assert [s["mixed"] for s in data["studies"]] == [False, True] and data["mixed"]
    assert data["studies"][1]["runs"] == {"1": 1, "2": 1, "3": 1}


def test_same_rows_tells_equal_stores_from_a_changed_one(fig3_store, copy, capsys):
    """scripts/same_rows.py, the check behind docs/results-store.md's "Numbers across CPUs"."""
    import importlib.util
    import pathlib

    path = pathlib.Path(__file__).parents[1] / "scripts" / "same_rows.py"
    spec = importlib.util.spec_from_file_location("same_rows", path)
    same_rows = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(same_rows)
    assert same_rows.main([str(fig3_store), str(copy)]) == 0
    out = capsys.readouterr().out
    assert "fig3: 8 runs equal in every row, 0 differ" in out and "pool: 6 runs equal in every row, 0 differ" in out
    _sql(copy, "UPDATE episodes SET bumps = bumps + 1 WHERE idx = 1 AND run_id = "
               "(SELECT r.id FROM runs r JOIN studies s ON s.id = r.study_id WHERE s.name = 'pool' ORDER BY r.run_key LIMIT 1)",
         DROP_TWO_FIG3_RUNS)
    assert same_rows.main([str(fig3_store), str(copy)]) == 1
    out = capsys.readouterr().out
    assert "pool: 5 runs equal in every row, 1 differ (first differing episode: pool-000 1)" in out
    assert "fig3: 6 runs equal" in out and "only in " in out and ": 2; only in" in out
