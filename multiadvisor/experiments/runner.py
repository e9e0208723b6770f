"""Runs the paper's studies into a results store: the advisor pool, the figures' curves and
the growing pool, on any task family (``multiadvisor.families``; Five Rooms by default), in
batches computed by an executor (``executors``: local or Ray), resumable after any
interruption.

Every run is planned deterministically from (study seed, study, run index), so a study that
is run again skips the runs already recorded and runs only what is missing; a run's rows
are committed in one transaction when its batch finishes (a SIGKILL loses at most the batch
in flight). How runs are grouped into batches never changes a result: tabular agents
vmapped together give the same results as each agent alone, and neural agents are always
computed at one fixed shape (``Trainer.run_chunk_batch``; docs/experiments.md).

Design choices (docs/experiments.md):
- the pool is drawn without replacement from the family's members (Five Rooms: the 676
  configurations); targets of advised agents are drawn from the members *not* in the pool,
  so no agent ever advises its own task and "100 advisors" is always the whole pool;
- the curves of one figure are paired: run r of every curve has the same target, key and
  (for equal counts) the same advisors, which removes the door-position effect from the
  differences between curves.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import pathlib
import subprocess
from typing import Sequence

import numpy as np

from multiadvisor.learner.config import check_positive, check_seed

from .checkpoints import load_run_agent
from .claims import POOL_CURVE, curve_label
from .definitions import BUILTIN_STUDIES, Profile, expand_studies, get_profile, required_pool_size
from .entropy import ADVISOR_KINDS, measure
from .store import ResultsStore

DEFAULT_FAMILY = "five_rooms"
OWNER_FILE = ".owner.json"  # in each agents folder: whose agents it holds


def seed_for(*parts: object) -> int:
    """A 32-bit seed from any parts, stable across processes and platforms."""
    digest = hashlib.sha256("/".join(map(str, parts)).encode()).digest()
    return int.from_bytes(digest[:4], "little")


def code_version() -> str:
    from multiadvisor import __version__

    try:
        root = pathlib.Path(__file__).resolve().parents[2]
        commit = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=5
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True, text=True, timeout=5,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        commit, dirty = "", ""
    return f"{__version__}+{commit}{'.dirty' if dirty else ''}" if commit else __version__


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """Everything that defines one run, before it runs."""

    run_key: str
    kind: str  # 'pool' | 'advised' | 'growing'
    curve: str  # the label of the curve as run (advisor counts as used)
    role: str  # the paper's label of the curve (what the claims refer to)
    member: int  # the task: a member of the study's family (Five Rooms: door_id(doors))
    advisors: tuple[str, ...]  # run keys of the advising agents
    rho: float | None
    correction: bool
    episodes: int
    seed: int
    advisor_study: str = "pool"  # where the advisors' runs live: 'pool' or this study


def bdpi_config(profile: Profile, backend: str):
    from multiadvisor.learner.config import BDPIConfig

    return BDPIConfig(backend=backend, **dict(profile.config_overrides))


def resolve_profile(name: str, pool_size: int | None = None, family=DEFAULT_FAMILY) -> Profile:
    profile = get_profile(name)
    members = _family(family).num_members
    if pool_size is not None:
        if not 1 <= pool_size <= members - 1:
            raise ValueError(f"pool size must lie in 1..{members - 1} (the family has {members} members), got {pool_size}")
        profile = dataclasses.replace(profile, pool_size=int(pool_size))
    return profile


def _family(family):
    from multiadvisor.families import get_family

    return get_family(family)


def check_study(name: str, profile: Profile, family=DEFAULT_FAMILY, studies: dict | None = None) -> tuple[str, ...]:
    """The studies ``name`` stands for among ``studies`` (a name -> curves mapping, None for
    a growing pool; default: the built-in studies), after checking the pool and the family
    are large enough for each: call it before anything is written."""
    family = _family(family)
    studies = BUILTIN_STUDIES if studies is None else studies
    names = expand_studies(name, studies)
    if profile.pool_size >= family.num_members and any(studies[s] is not None for s in names):
        raise ValueError(
            f"the pool of {profile.pool_size} advisors leaves no target in the {family.name} family "
            f"({family.num_members} members): use a smaller --pool-size"
        )
    for study in names:
        curves = studies[study]
        if curves is None and profile.growing_total > family.num_members:
            raise ValueError(f"the growing pool needs {profile.growing_total} members; the {family.name} family has "
                             f"{family.num_members}")
        if curves is not None and any(c.n_advisors == "best" for c in curves):
            try:
                family.distance(0, 0)
            except NotImplementedError:
                raise ValueError(f"study {study!r} has a 'best advisor' curve, and the {family.name} family "
                                 "defines no distance between members") from None
        need = required_pool_size(curves, profile)
        if need > profile.pool_size:
            raise ValueError(
                f"the pool of {profile.pool_size} advisors is too small for study {study!r} with profile "
                f"{profile.name!r}: a curve needs {need} advisors"
            )
    _check_gymnasium_env(family)
    return names


def _check_gymnasium_env(family) -> None:
    """A family trained through Gymnasium (no JAX core) checked on its member 0 before anything
    is written: its ``make_env`` gives the spaces the family declares (``TaskFamily`` checks
    them) and names a step limit, without which one episode could hold the study for ever."""
    if family.has_jax_core:
        return
    from multiadvisor.learner.gym_spaces import step_limit

    env = family.make_env(0)
    try:
        if step_limit(env) is None:
            raise ValueError(f"the {family.name} family's make_env(0) gives an environment that names no step limit "
                             "(no TimeLimit wrapper, no max_episode_steps): an episode that never ends would hold "
                             "the study for ever; wrap it in gymnasium.wrappers.TimeLimit (docs/task-families.md)")
    finally:
        env.close()


# -- planning ----------------------------------------------------------------------------------


def plan_pool(profile: Profile, seed: int, size: int | None = None, episodes: int | None = None,
              family=DEFAULT_FAMILY) -> list[RunSpec]:
    members = _family(family).num_members
    size = profile.pool_size if size is None else size
    episodes = check_positive(profile.pool_episodes if episodes is None else episodes, "pool episodes")
    if not 1 <= size <= members:
        raise ValueError(f"pool size must lie in 1..{members}, got {size}")
    # The same draws for every family of the same size; Five Rooms' plans predate families.
    ids = np.random.default_rng(seed_for(seed, "pool", size)).choice(members, size, replace=False)
    label = POOL_CURVE
    return [
        RunSpec(f"pool-{k:03d}", "pool", label, label, int(c), (), None, True, episodes,
                seed_for(seed, "pool", k))
        for k, c in enumerate(ids)
    ]


def run_labels(curves: Sequence, profile: Profile) -> list[str]:
    """Each curve's label as the profile runs it: its advisor count capped by the profile's
    pool, so two curves the cap makes alike share one."""
    return [curve_label(profile.advisors(c), c.rho, c.correction) for c in curves]


def plan_figure(study: str, profile: Profile, seed: int, pool: Sequence[RunSpec],
                family=DEFAULT_FAMILY, curves=None) -> list[RunSpec]:
    """The runs of figure ``study``: its curves (default: the built-in figure's), paired."""
    from multiadvisor.families import best_member

    family = _family(family)
    curves = BUILTIN_STUDIES[study] if curves is None else curves
    need = required_pool_size(curves, profile)
    if need > len(pool):
        raise ValueError(
            f"the pool of {len(pool)} advisors is too small for study {study!r} with profile "
            f"{profile.name!r}: a curve needs {need} advisors"
        )
    max_runs = max(profile.runs(c) for c in curves)
    in_pool = {p.member for p in pool}
    candidates = np.array([c for c in range(family.num_members) if c not in in_pool])
    if len(candidates) == 0:
        raise ValueError(f"every member of the {family.name} family is in the pool: no target is left to advise")
    rng = np.random.default_rng(seed_for(seed, study, "targets"))
    targets = rng.choice(candidates, max_runs, replace=max_runs > len(candidates))
    labels = run_labels(curves, profile)
    specs = []
    for curve, label in zip(curves, labels):
        n = profile.advisors(curve)
        if labels.count(label) > 1:  # capped counts made two curves alike: keep them apart
            label = f"{label} (as {curve.role})"
        for r in range(profile.runs(curve)):
            member = int(targets[r])
            if n == 0:
                advisors: tuple[str, ...] = ()
            elif n == "best":
                advisors = (pool[best_member(family, member, [p.member for p in pool])].run_key,)
            else:
                # the same subset for every curve with this count (paired curves)
                pick = np.random.default_rng(seed_for(seed, study, "advisors", r, n)).choice(len(pool), n, replace=False)
                advisors = tuple(pool[int(k)].run_key for k in sorted(pick))
            specs.append(RunSpec(
                run_key=f"{_slug(curve.role)}-{r:03d}", kind="advised", curve=label, role=curve.role, member=member,
                advisors=advisors, rho=curve.rho, correction=curve.correction, episodes=profile.episodes,
                seed=seed_for(seed, study, r),
            ))
    return specs


def plan_growing(profile: Profile, seed: int, family=DEFAULT_FAMILY, study: str = "growing") -> list[list[RunSpec]]:
    """Stages of the growing pool ``study``: the first stage holds its ``start`` agents from
    scratch (shared by the chains, none advised by another: trained together), then stage k
    holds agent k of every chain (one chain per rho), advised by agents 0..k-1 of its chain."""
    members = _family(family).num_members
    total, start = profile.growing_total, profile.growing_start
    if not 1 <= start < total <= members:
        raise ValueError(f"growing pool: need 1 <= start ({start}) < total ({total}) <= family members ({members})")
    ids = np.random.default_rng(seed_for(seed, study, "targets")).choice(members, total, replace=False)
    scratch_label = "growing pool: from scratch"
    stages = [[RunSpec(f"scratch-{k:03d}", "growing", scratch_label, scratch_label, int(ids[k]), (),
                       None, True, profile.episodes, seed_for(seed, study, k), study)
               for k in range(start)]]
    for k in range(start, total):
        stage = []
        for rho in profile.growing_rhos:
            label = f"growing pool, rho={float(rho)!r}"
            earlier = tuple(f"scratch-{m:03d}" for m in range(start)) + tuple(
                f"{_slug(label)}-{m:03d}" for m in range(start, k))
            stage.append(RunSpec(f"{_slug(label)}-{k:03d}", "growing", label, label, int(ids[k]),
                                 earlier, float(rho), True, profile.episodes, seed_for(seed, study, k), study))
        stages.append(stage)
    return stages


def _slug(label: str) -> str:
    return "".join(ch if ch.isalnum() or ch in ".=" else "-" for ch in label).strip("-")


def _last_line(error: str | None) -> str:
    """The last line of a failed run's recorded error (a traceback's: the exception)."""
    lines = (error or "").strip().splitlines()
    return lines[-1] if lines else "no error recorded"


class StudyRunner:
    """Runs studies of one family, profile, seed and backend into one results store.

    ``executor`` computes the batches (``executor_choice.make_executor``: local by default, or
    Ray); whatever computes them, only this object writes the store."""

    def __init__(self, db: str | os.PathLike, profile: str | Profile = "quick", seed: int = 0,
                 backend: str = "tabular", progress: bool = True, parallel_agents: int | None = None,
                 pool_size: int | None = None, family=DEFAULT_FAMILY, executor=None, studies: dict | None = None,
                 allow_mixed: bool = False, batch_size: int | None = None, comparisons: dict | None = None):
        from .executors import LocalExecutor

        self.family = _family(family)
        if isinstance(profile, Profile):  # a custom scale (benchmarks/study_cost.py)
            self.profile = profile if pool_size is None else dataclasses.replace(profile, pool_size=pool_size)
        else:
            self.profile = resolve_profile(profile, pool_size, self.family)
        self.seed = check_seed(seed, "the study seed")  # before the store is made
        self.backend = backend
        self.config = bdpi_config(self.profile, backend)  # validates the backend
        self.db = pathlib.Path(db)
        self.store = ResultsStore(self.db)
        self.progress = progress
        if batch_size is not None:  # the old name
            from .study_file import deprecated

            deprecated("StudyRunner(batch_size=...)", "parallel_agents=...", "StudyRunner")
            parallel_agents = parallel_agents or batch_size
        #: agents trained side by side in one batch (the profile's unless given)
        self.parallel_agents = int(parallel_agents or self.profile.parallel_agents)
        self.executor = executor if executor is not None else LocalExecutor()
        #: the studies this runner knows: name -> a figure's curves, or None for a growing pool
        self.studies = BUILTIN_STUDIES if studies is None else dict(studies)
        #: study name -> the comparisons its report checks (a study file's [[compare]] tables)
        self.comparisons = dict(comparisons or {})
        self.version = code_version()
        self._tables: dict[tuple[str, str], np.ndarray] = {}
        # Resuming under other numerics (provenance.NUMERICS_FIELDS) is refused unless allowed.
        self.allow_mixed = bool(allow_mixed)
        self._provenance: dict | None = None

    def close(self) -> None:
        self.store.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- studies ---------------------------------------------------------------------------
    def _study_id(self, name: str, definition: dict) -> int:
        return self.store.ensure_study(name, self.profile.name, self.family.name, self.seed, definition)

    def _definition(self, **extra) -> dict:
        return {"profile": self.profile.definition(), "config": self.config.to_json(),
                "backend": self.backend, **extra}

    def agents_dir(self, study: str) -> pathlib.Path:
        prefix = "" if self.family.name == DEFAULT_FAMILY else f"{self.family.name}-"
        return self.db.parent / f"{self.db.stem}-agents" / (
            f"{prefix}{study}-{self.profile.name}-{self.backend}-seed{self.seed}")

    def _claim(self, folder: pathlib.Path, study: str) -> pathlib.Path:
        """The agents folder of a study, created with an owner file (store, study, profile,
        family, backend, seed); a folder that another store or study owns is refused, since its
        agents would be overwritten (names joined by '-' can coincide: 'a-b' + 'c', 'a' + 'b-c').
        A folder without an owner file (written before there was one) is claimed unless it holds
        checkpoints and none of them is this store's."""
        import json
        import os

        owner = {"store": self.db.name, "study": study, "profile": self.profile.name, "family": self.family.name,
                 "backend": self.backend, "seed": self.seed}
        text = json.dumps(owner, sort_keys=True)
        marker = folder / OWNER_FILE
        folder.mkdir(parents=True, exist_ok=True)
        if not marker.exists():
            held = {p.name for p in folder.glob("*.npz")}
            ours = {pathlib.Path(a["path"]).name for a in self.store.agents()
                    if (self.db.parent / a["path"]).resolve().parent == folder.resolve()}
            if held and not held & ours:
                raise ValueError(f"{folder} holds checkpoints of another store or study ({len(held)}, none of "
                                 f"them {self.db.name}'s): use another --db (its folder) or study name or profile")
            temporary = folder / f".{OWNER_FILE}.{os.getpid()}.tmp"
            try:
                temporary.write_text(text, encoding="utf-8")
            except OSError as error:  # read-only, full: say which folder, before anything is computed
                raise ValueError(f"{folder}: the agents folder beside {self.db.name}, where the study's checkpoints "
                                 f"go, cannot be written ({error.strerror or error})") from None
            try:
                os.link(temporary, marker)  # atomic and exclusive: of two processes, one owns the folder
            except FileExistsError:
                pass
            except OSError:  # a file system without hard links: exclusive, if not atomic
                try:
                    with open(marker, "x", encoding="utf-8") as handle:
                        handle.write(text)
                except FileExistsError:
                    pass
            finally:
                temporary.unlink(missing_ok=True)
        try:
            found = json.loads(marker.read_text(encoding="utf-8"))
        except (OSError, ValueError) as error:
            raise ValueError(f"{marker}: unreadable owner file of an agents folder ({error})") from None
        if found != owner:
            raise ValueError(f"{folder} holds the agents of {found}, not of {owner}: their checkpoints would be "
                             "overwritten; use another --db (its folder) or another study name or profile")
        return folder

    def plan_pool(self) -> list[RunSpec]:
        return plan_pool(self.profile, self.seed, family=self.family)

    def plan_figure(self, study: str, pool: Sequence[RunSpec] | None = None) -> list[RunSpec]:
        return plan_figure(study, self.profile, self.seed, self.plan_pool() if pool is None else pool, self.family,
                           self.studies[study])

    def run_pool(self, size: int | None = None, episodes: int | None = None) -> tuple[int, list[RunSpec]]:
        specs = plan_pool(self.profile, self.seed, size, episodes, self.family)
        name = "pool"
        # only what defines the pool, so every study of the profile shares it
        definition = {"size": len(specs), "episodes": specs[0].episodes, "config": self.config.to_json(),
                      "backend": self.backend}
        study_id = self._study_id(name, definition)
        self._run_specs(name, study_id, specs)
        return study_id, specs

    def _figure_definition(self, study: str, specs: list[RunSpec]) -> dict:
        compared = {"comparisons": [dataclasses.asdict(c) for c in self.comparisons[study]]} \
            if self.comparisons.get(study) else {}  # absent when none: earlier stores' definitions hold no key
        return self._definition(curves=[dataclasses.asdict(c) for c in self.studies[study]],
                                curve_roles={s.role: s.curve for s in specs}, **compared)

    def store_comparisons(self, name: str) -> None:
        """Stores this runner's comparisons for the figure studies ``name`` stands for again:
        another process may have stored its own since ``run`` began (a study file's
        [[compare]] tables are not part of what identifies a study), and this process's report
        must check this process's."""
        names = [s for s in check_study(name, self.profile, self.family, self.studies) if self.studies[s] is not None]
        if names:
            pool = self.plan_pool()
            for study in names:
                self._study_id(study, self._figure_definition(study, self.plan_figure(study, pool)))

    def run(self, name: str) -> list[int]:
        """Runs study ``name`` (or 'all'), the pool first; returns the study ids."""
        names = check_study(name, self.profile, self.family, self.studies)
        ids = []
        pool_specs = None
        for study in names:
            if self.studies[study] is None:
                ids.append(self._run_growing(study))
                continue
            if pool_specs is None:
                pool_study, pool_specs = self.run_pool()
                ids.append(pool_study)
            specs = self.plan_figure(study, pool_specs)
            study_id = self._study_id(study, self._figure_definition(study, specs))
            self._run_specs(study, study_id, specs)
            ids.append(study_id)
        return sorted(set(ids))

    def _run_growing(self, study: str = "growing") -> int:
        stages = plan_growing(self.profile, self.seed, self.family, study)
        labels = {s.curve: s.curve for stage in stages for s in stage}
        study_id = self._study_id(study, self._definition(curve_roles=labels))
        done = self.store.completed_run_keys(study_id)
        missing = [s for stage in stages for s in stage if s.run_key not in done]
        bar = _progress_bar(self.progress, total=sum(s.episodes for s in missing),
                            desc=f"{study} ({len(missing)} of {sum(map(len, stages))} runs)")
        try:
            for stage in stages:  # agent k needs agents 0..k-1: one stage at a time
                self._run_specs(study, study_id, stage, bar)
        finally:
            bar.close()
        return study_id

    def discard_failed(self, name: str | None = None) -> int:
        """Forget the failed runs of study ``name`` (or 'all') and its pool, of the pool alone for
        None, so that the next ``run`` (or ``run_pool``) computes them again; returns how many
        were discarded."""
        names = self._with_pool(name)
        discarded = 0
        for row in self._own_studies(names):
            with self._lock(row["name"], int(row["id"])):  # not while another process runs it
                discarded += self.store.discard_failed_runs(int(row["id"]))
        return discarded

    def failed_runs(self, name: str | None = None) -> list[tuple[str, str, str]]:
        """(study, run key, the error's last line) of every failed run of study ``name`` (or
        'all') and its pool; of the pool alone for None."""
        names = self._with_pool(name)
        return [(row["name"], run["run_key"], _last_line(run["error"])) for row in self._own_studies(names)
                for run in self.store.runs(study_id=int(row["id"]), status="failed")]

    def _with_pool(self, name: str | None) -> set[str]:
        """The names of study ``name`` (or 'all': its studies) and of the pool; the pool alone for None."""
        return {"pool"} | (set() if name is None else set(check_study(name, self.profile, self.family, self.studies)))

    def _own_studies(self, names) -> list[dict]:
        """The store's studies named in ``names`` of this runner's family, profile and seed."""
        return [row for row in self.store.studies() if row["name"] in names and row["profile"] == self.profile.name
                and row["seed"] == self.seed and row["family"] == self.family.name]

    # -- resuming: numerics and other processes ----------------------------------------------
    def provenance(self) -> dict:
        """Where this runner's runs are computed (the executor's workers; else this process)."""
        if self._provenance is None:
            from .provenance import current, for_runs

            probe = getattr(self.executor, "provenance", None)
            self._provenance = for_runs(probe() if probe is not None else current(), self._fixed_shape(),
                                        self.backend != "tabular")
        return self._provenance

    def _fixed_shape(self) -> bool:
        """Whether this runner's batches run at the neural fixed shape (``Trainer.fixed_shape``;
        a family without a JAX core trains each agent alone)."""
        return self.backend != "tabular" and self.family.has_jax_core

    def check_numerics(self, name: str) -> None:
        """Before anything of study ``name`` (or 'all') is computed: refuse to resume it where
        its recorded runs, or those of its advisors, came from other numerics (unless
        ``allow_mixed``). ``_run_specs`` checks each study again as it reaches it."""
        if self.allow_mixed:
            return
        plans: dict[str, list[RunSpec]] = {}
        for study in check_study(name, self.profile, self.family, self.studies):
            if self.studies[study] is None:
                plans[study] = [s for stage in plan_growing(self.profile, self.seed, self.family, study) for s in stage]
            else:
                plans.setdefault("pool", self.plan_pool())
                plans[study] = self.plan_figure(study, plans["pool"])
        stored = {row["name"]: int(row["id"]) for row in self._own_studies(set(plans))}
        for study, specs in plans.items():
            done = self.store.completed_run_keys(stored[study]) if study in stored else set()
            missing = [s for s in specs if s.run_key not in done]
            advisor_studies = {s.advisor_study for s in missing if s.advisors} - {study}
            ids = [stored[n] for n in [study, *sorted(advisor_studies)] if n in stored]
            if missing and ids:
                self._check_numerics(study, ids)

    def _check_numerics(self, study: str, study_ids: Sequence[int]) -> None:
        """Raise if the done runs of ``study_ids`` (a study and where its advisors live) came
        from numerics other than this runner's; runs of unknown provenance are compatible."""
        if self.allow_mixed:
            return
        from .provenance import mixing_error

        table = self.store.provenances()
        counts: dict[int, int] = {}
        for study_id in study_ids:
            for run in self.store.runs(study_id=study_id):
                if run["provenance_id"] is not None:
                    counts[run["provenance_id"]] = counts.get(run["provenance_id"], 0) + 1
        error = mixing_error(f"{self.db}: study {study!r} (profile {self.profile.name!r}, family "
                             f"{self.family.name!r}, seed {self.seed}) or its advisors",
                             [(table[p], n) for p, n in counts.items()], self.provenance())
        if error:
            raise ValueError(error)

    def _lock(self, study: str, study_id: int):
        """Held while a study's missing runs are planned, computed and recorded (study_lock)."""
        from .study_lock import StoreLock

        return StoreLock(self.db, f"study-{study_id}", f"study {study!r} (id {study_id}) of {self.db}")

    # -- running -----------------------------------------------------------------------------
    def _run_specs(self, study: str, study_id: int, specs: Sequence[RunSpec], bar=None) -> None:
        with self._lock(study, study_id):  # another process running it: wait, then see what it left
            done = self.store.completed_run_keys(study_id)
            missing = [s for s in specs if s.run_key not in done]
            if not missing:
                return
            advisor_studies = {s.advisor_study for s in missing if s.advisors} - {study}
            self._check_numerics(study, [study_id] + [int(r["id"]) for r in self._own_studies(advisor_studies)])
            self._run_missing(study, study_id, specs, missing, bar)

    def _run_missing(self, study: str, study_id: int, specs, missing, bar) -> None:
        self._claim(self.agents_dir(study), study)  # before anything is computed
        own_bar = bar is None
        if own_bar:
            bar = _progress_bar(self.progress, total=sum(s.episodes for s in missing),
                                desc=f"{study} ({len(missing)} of {len(specs)} runs)")
        try:
            blocked = self._advised_by_failed_runs(missing)
            if blocked:  # recorded as failed, naming the advisor; the rest of the study goes on
                advisor_ids = self._advisor_ids(missing)
                for spec in (s for s in missing if s.run_key in blocked):
                    self.store.record_run(study_id, {**self._run_row(spec, advisor_ids, 0.0), "status": "failed",
                                                     "error": blocked[spec.run_key], "env_steps": 0},
                                          _no_episodes(), provenance=self.provenance())
                    bar.update(spec.episodes)
                missing = [s for s in missing if s.run_key not in blocked]
            missing, twins = split_twins(missing)
            jobs = self._jobs(missing)
            # Both executors report a job's episodes after the previous outcome and before its
            # own, so what arrives between two outcomes belongs to the second.
            spent = [0]

            def progress(episodes: int) -> None:
                spent[0] += episodes
                bar.update(episodes)

            while jobs:
                retry = []
                for index, outcome in self.executor.run(jobs, progress):
                    job, done_for_job, spent[0] = jobs[index], spent[0], 0
                    if outcome.error is not None and len(job.specs) > 1:  # find the failing run
                        retry.extend(dataclasses.replace(job, specs=(spec,), advice=job.advice[k:k + 1], parallel_agents=1)
                                     for k, spec in enumerate(job.specs))
                        bar.total += done_for_job  # those episodes are trained again, one run at a time
                        bar.refresh()
                        continue
                    if outcome.error is not None:
                        bar.update(job.episodes - done_for_job)  # a failed run is finished too
                    self._record(study, study_id, job, outcome, twins)
                    bar.update(sum(t.episodes for spec in job.specs for t in twins[spec.run_key]))
                jobs = retry
        finally:
            if own_bar:
                bar.close()

    def _jobs(self, specs: Sequence[RunSpec]) -> list:
        """Balanced batches of runs with the same episodes and correction (100 runs at most
        64 a batch: two of 50, not one full and one padded)."""
        from .executors import BatchJob

        width = self.parallel_agents
        groups: dict[tuple[int, bool], list[RunSpec]] = {}
        for spec in specs:
            groups.setdefault((spec.episodes, spec.correction), []).append(spec)
        jobs = []
        for group in groups.values():
            count = -(-len(group) // width)
            size = -(-len(group) // count)
            for start in range(0, len(group), size):
                batch = tuple(group[start:start + size])
                advice = np.stack([self.advice_for(s) for s in batch]).astype(np.float32)
                jobs.append(BatchJob(self.family, self.config, batch, advice, size))
        return jobs

    def advice_for(self, spec: RunSpec) -> np.ndarray:
        """The (observations, actions) advice table a run acts on: Eq. 7 over its advisors, or uniform."""
        from multiadvisor.learner.equations import combine_advisors
        from multiadvisor.learner.train import uniform_advice

        if not spec.advisors:
            return np.asarray(uniform_advice(self.family.num_observations, self.family.num_actions))
        tables = np.stack([self._table(spec.advisor_study, key) for key in spec.advisors])
        return np.asarray(combine_advisors(tables, spec.rho))

    def _advisor_study_id(self, advisor_study: str) -> int:
        rows = self._own_studies({advisor_study})
        if not rows:
            raise ValueError(f"no {advisor_study!r} study of family {self.family.name!r}, profile "
                             f"{self.profile.name!r}, seed {self.seed} in {self.db}")
        return int(rows[0]["id"])

    def _table(self, advisor_study: str, run_key: str) -> np.ndarray:
        """The advisor's actor on every observation, loaded once from its checkpoint."""
        if (advisor_study, run_key) not in self._tables:
            from multiadvisor.learner.checkpoint import MissingCheckpoint

            study_id = self._advisor_study_id(advisor_study)
            runs = {r["id"]: r for r in self.store.runs(study_id=study_id)}
            for agent in self.store.agents(study_id=study_id):
                run = runs.get(agent["run_id"])
                key = None if run is None else run["run_key"]
                if key is None or (advisor_study, key) in self._tables:
                    continue
                path = pathlib.Path(agent["path"])
                path = path if path.is_absolute() else self.db.parent / path
                try:  # an agent of another task or backend put in its place would advise wrongly
                    self._tables[(advisor_study, key)] = load_run_agent(self.store, run, path, self.family).advice_table()
                except MissingCheckpoint as error:  # a store copied without its agents, or one deleted
                    raise MissingCheckpoint(
                        f"{error}: advisor run {key!r} of study {advisor_study!r} is recorded done, so the study "
                        "does not train it again; put its agents folder back where the store's agents rows "
                        "point, or train the same pool into another store and copy its agents there "
                        "(docs/experiments.md, 'Advice executed alone')") from None
            if (advisor_study, run_key) not in self._tables:
                failed = [r for r in self.store.runs(study_id=study_id, status="failed") if r["run_key"] == run_key]
                if failed:  # the advisor's run failed: say why, not only that its agent is missing
                    raise ValueError(f"advisor run {run_key!r} of study {advisor_study!r} failed "
                                     f"({_last_line(failed[-1]['error'])}); see the runs table's error column, "
                                     "and --retry-failed to run it again")
                raise ValueError(f"advisor run {run_key!r} of study {advisor_study!r} has no agent checkpoint")
        return self._tables[(advisor_study, run_key)]

    def _run_ids(self, advisor_study: str) -> dict[str, int]:
        """Run key -> run id of the advisor study's recorded runs, done or failed."""
        study_id = self._advisor_study_id(advisor_study)
        return {r["run_key"]: r["id"] for r in self.store.runs(study_id=study_id, status=None)}

    def _advisor_ids(self, specs: Sequence[RunSpec]) -> dict[str, dict[str, int]]:
        """Advisor study -> (run key -> run id), for the studies that advise ``specs``."""
        return {name: self._run_ids(name) for name in {s.advisor_study for s in specs if s.advisors}}

    def _run_row(self, spec: RunSpec, advisor_ids: dict[str, dict[str, int]], wall: float) -> dict:
        """The ``runs`` columns of a run (status, error and steps aside)."""
        i, j = self.family.member_columns(spec.member)
        return {
            "run_key": spec.run_key, "kind": spec.kind, "curve": spec.curve,
            "curve_json": {"role": spec.role, "n_advisors": len(spec.advisors), "rho": spec.rho,
                           "correction": spec.correction, "member": spec.member},
            "backend": self.backend, "config_json": self.config.to_json(), "seed": spec.seed,
            "member_i": i, "member_j": j,
            "advisor_ids_json": [advisor_ids[spec.advisor_study][key] for key in spec.advisors],
            "rho": spec.rho, "correction": spec.correction, "episodes": spec.episodes,
            "code_version": self.version, "wall_s": wall,
        }

    def _advised_by_failed_runs(self, specs: Sequence[RunSpec]) -> dict[str, str]:
        """Run key -> why it cannot be computed, for each run that an advisor recorded as failed
        would advise (its advice would not be the one the study defines)."""
        failed: dict[str, dict[str, str]] = {}
        for name in {s.advisor_study for s in specs if s.advisors}:
            rows = self._own_studies({name})
            runs = self.store.runs(study_id=int(rows[0]["id"]), status="failed") if rows else []
            failed[name] = {r["run_key"]: r["error"] for r in runs}
        blocked = {}
        for spec in specs:
            bad = [key for key in spec.advisors if key in failed.get(spec.advisor_study, {})]
            if bad:
                blocked[spec.run_key] = (
                    f"not computed: its advisor run {bad[0]!r} of study {spec.advisor_study!r} failed "
                    f"({_last_line(failed[spec.advisor_study][bad[0]])})"
                    + (f", and {len(bad) - 1} more of its advisors" if len(bad) > 1 else "")
                    + "; --retry-failed on this run's study computes the advisor, if it is still failed, then this run")
        return blocked

    def _record(self, study: str, study_id: int, job, outcome, twins: dict[str, list[RunSpec]] | None = None) -> None:
        """Write a finished job's runs (done, or failed with the error), each in one transaction,
        and each run's ``twins`` (``split_twins``) with the same outcome, at no wall time of their own."""
        from multiadvisor.learner.agent import Agent

        from .executors import learner_for

        learner = learner_for(self.family, self.config)
        wall = outcome.wall_s / len(job.specs)
        advisor_ids = self._advisor_ids(job.specs)
        out_dir = self.agents_dir(study)  # claimed by _run_missing before the jobs ran
        from .provenance import differences, for_runs

        provenance = (for_runs(outcome.provenance, self._fixed_shape(), self.backend != "tabular")
                      if outcome.provenance else self.provenance())
        if not self.allow_mixed:  # a worker unlike the one asked before the study resumed
            different = differences(self.provenance(), provenance)
            if different:
                raise ValueError(f"{self.db}: study {study!r}: a batch was computed with other numerics than the "
                                 f"study's ({'; '.join(different)}); nothing of it is recorded. Give every worker "
                                 "the same software and devices, or pass --allow-mixed")
        for k, spec in enumerate(job.specs):
            same = [(target, self._run_row(target, advisor_ids, wall if target is spec else 0.0))
                    for target in (spec, *(twins or {}).get(spec.run_key, ()))]
            error = outcome.error
            if error is None:
                state, log = outcome.states[k], outcome.logs[k]
                try:  # an actor that diverged (NaN weights) is no agent to keep: that run fails, the study goes on
                    agent = Agent.from_training(learner, state, doors=self.family.door_pair(spec.member),
                                                seed=spec.seed, episodes=spec.episodes, family=self.family.name,
                                                member=spec.member)
                except ValueError as refused:
                    error = f"the trained agent cannot be kept: {refused}"
            if error is not None:
                for _, run in same:
                    self.store.record_run(study_id, {**run, "status": "failed", "error": error,
                                                     "env_steps": 0}, _no_episodes(), provenance=provenance)
                continue
            # an advisor: its entropy lives in the store (experiments/entropy.py), written with the run
            entropy = (measure(self.family, spec.member, agent.advice_table()).as_row()
                       if spec.kind in ADVISOR_KINDS else None)
            for target, run in same:
                path = out_dir / f"{target.run_key}.npz"
                agent.save(path)
                self.store.record_run(study_id, {**run, "status": "done", "env_steps": int(log["env_steps"][-1])},
                                      log, agent_path=os.path.relpath(path, self.db.parent), provenance=provenance,
                                      advisor_entropy=entropy)


def split_twins(specs: Sequence[RunSpec]) -> tuple[list[RunSpec], dict[str, list[RunSpec]]]:
    """The runs of ``specs`` to compute, and for each (by run key) the later runs that would
    compute it again: the same kind, target, advisors, rho, correction, episodes and seed (two
    curves made alike by an advisor count capped at the pool: "30 advisors (as 50 advisors)" and
    "(as 100 advisors)"). A run's numbers do not depend on its batch, so a twin takes its
    run's outcome as it is."""
    first: dict[tuple, str] = {}
    twins: dict[str, list[RunSpec]] = {}
    unique = []
    for spec in specs:
        identity = (spec.kind, spec.member, spec.advisors, spec.rho, spec.correction, spec.episodes, spec.seed,
                    spec.advisor_study)
        if identity in first:
            twins[first[identity]].append(spec)
        else:
            first[identity] = spec.run_key
            twins[spec.run_key] = []
            unique.append(spec)
    return unique, twins


def _no_episodes() -> dict[str, np.ndarray]:
    from multiadvisor.learner.episodes import empty_rows

    return empty_rows()


def _progress_bar(enabled: bool, total: int, desc: str):
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit="episode", disable=not enabled, dynamic_ncols=True)
