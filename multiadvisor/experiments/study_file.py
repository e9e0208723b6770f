"""Studies written as TOML files (docs/study-files.md): one way to define a study.

A study file names its pool, its episode count, the learner's configuration and its curves;
``load_study_file`` checks every field before anything runs and returns a ``StudyFile``: a
``Profile`` (the scale) and the curves, which the runner plans like a built-in figure. The
built-in figures are files of the same format shipped in ``studies/`` (curves only: their
scale comes from a profile), read by ``builtin_curves``.

In a ``[[curve]]`` table a list in any field expands to the product of the lists, the
first-written field outermost: ``advisors = [1, 4]`` with ``rho = [1.0, 0.8]`` gives the
curves (1, 1.0), (1, 0.8), (4, 1.0), (4, 0.8).
"""

from __future__ import annotations

import dataclasses
import itertools
import os
import pathlib
import sys
import tomllib
from importlib import resources
from typing import Any

from multiadvisor.learner.config import INT32_MAX, SEED_LIMIT, check_rho

from .claims import Comparison, curve_label

TOP_KEYS = ("name", "family", "backend", "episodes", "seed", "profile", "parallel_agents", "batch_size", "pool",
            "config", "curve", "growing", "compare")
POOL_KEYS = ("size", "episodes")
CURVE_KEYS = ("advisors", "rho", "correction", "runs")
COMPARE_KEYS = ("a", "b", "metric", "quantity")
COMPARE_METRICS = ("jumpstart", "long_run", "auc")  # stats.METRICS, named here to keep numpy out of parsing
#: what a [[compare]] table compares: the return, the wall bumps per episode, or a run's bumps
#: over its steps (``analysis.BUMP_RATE``, over all episodes: metric auc only)
COMPARE_QUANTITIES = ("return", "bumps", "bumps per step")
GROWING_KEYS = ("start", "total", "rho")
DEFAULT_PARALLEL_AGENTS = 64
MAX_RUNS = 100_000  # runs of one curve, each an agent trained: far past any study, short of planning's memory
POOL_STUDY = "pool"  # the study of the advisors' pool (StudyRunner.run_pool), not a file's name


def deprecated(old: str, new: str, where: str, meaning: str = "") -> None:
    """Says on stderr that ``old`` is an old spelling of ``new``, which ``where`` still takes."""
    print(f"multiadvisor: DeprecationWarning: {where}: {old} is deprecated, write {new}{meaning}",
          file=sys.stderr, flush=True)


@dataclasses.dataclass(frozen=True)
class Curve:
    """One curve of a figure: n_advisors is 0 (no advice), a count, or 'best'."""

    n_advisors: int | str
    rho: float | None
    correction: bool = True
    paper_runs: int = 20
    """Runs of the curve as its file gives them (the paper's, for the built-in figures);
    a profile may set its own (``Profile.runs``). The name is part of stored definitions."""

    @property
    def role(self) -> str:
        """The paper's label of this curve: the key the claims refer to."""
        return curve_label(self.n_advisors, self.rho, self.correction)


@dataclasses.dataclass(frozen=True)
class Profile:
    """The scale of a study: its pool, episode counts and run counts (a built-in profile, or
    what a study file sets)."""

    name: str
    pool_size: int
    pool_episodes: int
    episodes: int
    """Episodes of every advised (and growing-pool) agent."""
    runs_per_curve: int | None
    """None: the paper's run counts; else this many runs for every curve."""
    growing_start: int
    """Growing pool: agents trained from scratch before the first advised one."""
    growing_total: int
    """Growing pool: agents in all, per chain."""
    growing_rhos: tuple[float, ...]
    parallel_agents: int
    """Agents trained side by side, vmapped in one batch (no number depends on it)."""
    cap_advisors: bool = False
    """Cap advisor counts at the pool size (quick and smoke: their pools are small)."""
    config_overrides: tuple[tuple[str, object], ...] = ()
    """BDPIConfig fields changed from their defaults (smoke, and a study file's [config])."""

    def definition(self) -> dict:
        """The profile as a study's stored definition holds it. ``parallel_agents`` is stored
        under ``batch_size``, the key studies were first recorded with, so that a store
        written before keeps resuming (a stored definition must equal the runner's)."""
        fields = dataclasses.asdict(self)
        fields["batch_size"] = fields.pop("parallel_agents")
        return fields

    def runs(self, curve: Curve) -> int:
        return curve.paper_runs if self.runs_per_curve is None else self.runs_per_curve

    def advisors(self, curve: Curve) -> int | str:
        if curve.n_advisors in (0, "best") or not self.cap_advisors:
            return curve.n_advisors
        return min(int(curve.n_advisors), self.pool_size)


class StudyFileError(ValueError):
    """A study file that cannot run; the message names the file and the field."""

    def __init__(self, source: str, field: str, problem: str):
        super().__init__(f"{source}: {field}: {problem}")
        self.source, self.field, self.problem = source, field, problem


@dataclasses.dataclass(frozen=True)
class StudyFile:
    """A checked study file: what the runner needs to plan and run it."""

    name: str
    family: str
    backend: str
    seed: int
    profile: Profile
    curves: tuple[Curve, ...] | None
    """The figure's curves; None for a growing-pool study."""
    source: str = ""
    comparisons: tuple[Comparison, ...] = ()
    """The file's ``[[compare]]`` tables: A > B on a metric, checked by the report."""

    @property
    def studies(self) -> dict[str, tuple[Curve, ...] | None]:
        return {self.name: self.curves}


def load_study_file(path: str | os.PathLike) -> StudyFile:
    """Read and check a study file; a ``StudyFileError`` names the first problem found."""
    source = str(path)
    try:
        text = pathlib.Path(path).read_text(encoding="utf-8")
    except OSError as error:
        raise StudyFileError(source, "file", f"cannot be read ({error.strerror or error})") from None
    except UnicodeDecodeError as error:
        raise StudyFileError(source, "file", f"is not UTF-8 text (byte {error.start})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise StudyFileError(source, "file", f"is not valid TOML ({error})") from None
    return parse_study(data, source)


def parse_study(data: dict[str, Any], source: str = "<study>") -> StudyFile:
    """Check the parsed TOML of a study file (``source`` names it in errors)."""
    from multiadvisor.families import get_family
    from multiadvisor.learner.config import BDPIConfig

    _only(data, TOP_KEYS, source, "")
    name = _word(_required(data, "name", source, ""), source, "name")
    if name == POOL_STUDY:
        raise StudyFileError(source, "name", f"{POOL_STUDY!r} is the name of the advisors' pool that every figure "
                             "study shares; choose another")
    family_name = data.get("family", "five_rooms")
    if not isinstance(family_name, str):
        raise StudyFileError(source, "family", f"must be a family name, got {family_name!r}")
    try:
        family = get_family(family_name)
    except (ValueError, ImportError, AttributeError, TypeError) as error:
        raise StudyFileError(source, "family", str(error)) from None
    backend = data.get("backend", "tabular")
    config_fields = _table(data, "config", source)
    known = {f.name for f in dataclasses.fields(BDPIConfig)} - {"backend"}
    for key in config_fields:
        if key not in known:
            raise StudyFileError(source, f"config.{key}", f"is not a BDPIConfig field (known: {', '.join(sorted(known))})")
    try:
        BDPIConfig(backend=backend, **config_fields)
    except (ValueError, TypeError) as error:  # BDPIConfig's messages begin with the field's name
        named = [k for k in config_fields if str(error).startswith(f"{k} ")]
        field = "backend" if str(error).startswith("backend") else f"config.{named[0]}" if named else "config"
        raise StudyFileError(source, field, str(error)) from None
    seed = _integer(data.get("seed", 0), source, "seed", low=0, high=SEED_LIMIT - 1)
    episodes = _integer(_required(data, "episodes", source, ""), source, "episodes", low=1, high=INT32_MAX)
    if "batch_size" in data:  # the old spelling: agents vmapped together, not the learner's [config] batch_size
        if "parallel_agents" in data:
            raise StudyFileError(source, "batch_size", "and parallel_agents are one setting: keep parallel_agents")
        deprecated("batch_size", "parallel_agents", source,
                   " (agents trained side by side; the learner's batch of transitions is [config] batch_size)")
    key = "batch_size" if "batch_size" in data else "parallel_agents"
    parallel = _integer(data.get(key, DEFAULT_PARALLEL_AGENTS), source, key, low=1)
    profile_name = _word(data.get("profile", name), source, "profile")

    if ("curve" in data) == ("growing" in data):
        raise StudyFileError(source, "curve", "a study has either [[curve]] tables (a figure) or a [growing] table")
    pool_size, pool_episodes = 0, episodes
    growing = (0, 0, ())
    curves, comparisons = None, ()
    if "curve" in data:
        pool = _table(data, "pool", source, required=True)
        _only(pool, POOL_KEYS, source, "pool.")
        if family.num_members < 2:  # its pool would take every target
            raise StudyFileError(source, "pool", f"the {family.name} family has {family.num_members} member: a pool "
                                 "of advisors leaves no target to advise")
        pool_size = _integer(_required(pool, "size", source, "pool."), source, "pool.size", low=1,
                             high=family.num_members - 1)
        pool_episodes = _integer(pool.get("episodes", episodes), source, "pool.episodes", low=1, high=INT32_MAX)
        curves = parse_curves(data["curve"], source, pool_size=pool_size)
        comparisons = parse_comparisons(data.get("compare", []), curves, source)
        if any(c.n_advisors == "best" for c in curves):
            try:
                family.distance(0, 0)
            except NotImplementedError:
                raise StudyFileError(source, "curve.advisors", f"'best' needs a distance between members, and the "
                                     f"{family.name} family defines none") from None
    else:
        if "pool" in data:
            raise StudyFileError(source, "pool", "applies to [[curve]] studies: a [growing] study trains its own chain")
        if "compare" in data:
            raise StudyFileError(source, "compare", "applies to [[curve]] studies: it names curves of the file")
        table = _table(data, "growing", source, required=True)
        _only(table, GROWING_KEYS, source, "growing.")
        start = _integer(_required(table, "start", source, "growing."), source, "growing.start", low=1)
        total = _integer(_required(table, "total", source, "growing."), source, "growing.total", low=start + 1,
                         high=family.num_members)
        rhos = tuple(_rho(r, source, "growing.rho") for r in _as_list(_required(table, "rho", source, "growing.")))
        if not rhos:
            raise StudyFileError(source, "growing.rho", "needs at least one value")
        repeated = sorted({r for r in rhos if rhos.count(r) > 1})
        if repeated:  # one chain per rho: a repeat would plan the same runs twice
            raise StudyFileError(source, "growing.rho", f"repeats {', '.join(map(repr, repeated))}: each rho once")
        growing = (start, total, rhos)
    profile = Profile(profile_name, pool_size=pool_size, pool_episodes=pool_episodes, episodes=episodes,
                      runs_per_curve=None, growing_start=growing[0], growing_total=growing[1],
                      growing_rhos=growing[2], parallel_agents=parallel, config_overrides=tuple(config_fields.items()))
    return StudyFile(name, family.name, backend, seed, profile, curves, source, comparisons)


def parse_comparisons(tables: Any, curves: tuple[Curve, ...], source: str) -> tuple[Comparison, ...]:
    """The ``[[compare]]`` tables: ``a`` and ``b`` each name a curve of the file by its fields
    (``advisors``, ``rho``, ``correction``), ``metric`` one of ``COMPARE_METRICS`` (default
    auc) and ``quantity`` one of ``COMPARE_QUANTITIES`` (default return). Each becomes the
    claim-like comparison "A > B"."""
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise StudyFileError(source, "compare", "must be [[compare]] tables")
    roles = [c.role for c in curves]
    out: list[Comparison] = []
    for number, table in enumerate(tables, 1):
        where = f"compare[{number}]."
        _only(table, COMPARE_KEYS, source, where)
        labels = []
        for side in ("a", "b"):
            spec = _required(table, side, source, where)
            if not isinstance(spec, dict):
                raise StudyFileError(source, where + side, "must name a curve by its fields, e.g. "
                                     "{ advisors = 4, rho = 1.0 }")
            _only(spec, ("advisors", "rho", "correction"), source, f"{where}{side}.")
            _required(spec, "advisors", source, f"{where}{side}.")
            label = curve_label(*_curve_fields(spec, source, f"{where}{side}.", None))
            if label not in roles:
                raise StudyFileError(source, where + side, f"names no curve of the study ({label!r}; the curves: "
                                     f"{'; '.join(map(repr, roles))})")
            labels.append(label)
        if labels[0] == labels[1]:
            raise StudyFileError(source, where + "b", f"is the curve a names ({labels[0]!r})")
        metric = table.get("metric", "auc")
        if metric not in COMPARE_METRICS:
            raise StudyFileError(source, where + "metric", f"must be one of {', '.join(COMPARE_METRICS)}, got {metric!r}")
        quantity = table.get("quantity", "return")
        if quantity not in COMPARE_QUANTITIES:
            raise StudyFileError(source, where + "quantity",
                                 f"must be one of {', '.join(map(repr, COMPARE_QUANTITIES))}, got {quantity!r}")
        if quantity == "bumps per step" and metric != "auc":
            raise StudyFileError(source, where + "metric", f"bumps per step are a run's bumps over all its steps: "
                                 f"metric auc only, got {metric!r}")
        comparison = Comparison(labels[0], labels[1], metric, quantity=quantity)
        if comparison in out:
            raise StudyFileError(source, where[:-1], f"repeats compare[{out.index(comparison) + 1}]")
        out.append(comparison)
    return tuple(out)


def parse_curves(tables: Any, source: str, pool_size: int | None = None) -> tuple[Curve, ...]:
    """The curves of a list of ``[[curve]]`` tables, lists expanded; checks advisor counts
    against ``pool_size`` when given."""
    if not isinstance(tables, list) or not tables or not all(isinstance(t, dict) for t in tables):
        raise StudyFileError(source, "curve", "must be one or more [[curve]] tables")
    curves: list[Curve] = []
    seen: dict[str, int] = {}
    for number, table in enumerate(tables, 1):
        where = f"curve[{number}]."
        _only(table, CURVE_KEYS, source, where)
        if "advisors" not in table:
            raise StudyFileError(source, where + "advisors", "is missing (0 for no advice, N advisors, or \"best\")")
        if "runs" not in table:
            raise StudyFileError(source, where + "runs", "is missing (runs of the curve, at least 1)")
        fields = {key: _as_list(table[key]) for key in table}
        for key, values in fields.items():
            if not values:
                raise StudyFileError(source, where + key, "is an empty list")
        if len(fields["runs"]) > 1:  # the product would give curves that differ in nothing else
            raise StudyFileError(source, where + "runs", "must be one run count, not a list of them: curves of "
                                 "one table differ in advisors, rho or correction, and share their run count")
        keys = list(fields)
        for values in itertools.product(*(fields[k] for k in keys)):
            item = dict(zip(keys, values))
            n, rho, correction = _curve_fields(item, source, where, pool_size)
            runs = _integer(item["runs"], source, where + "runs", low=1, high=MAX_RUNS)
            curve = Curve(n, rho, correction, paper_runs=runs)
            if curve.role in seen:
                raise StudyFileError(source, where[:-1], f"gives the curve {curve.role!r} twice (its lists repeat a "
                                     "value)" if seen[curve.role] == number else
                                     f"repeats the curve {curve.role!r} of curve[{seen[curve.role]}]")
            seen[curve.role] = number
            curves.append(curve)
    return tuple(curves)


def _curve_fields(item: dict, source: str, where: str, pool_size: int | None) -> tuple[int | str, float | None, bool]:
    """A curve's advisors, rho and correction from a table holding them (``advisors`` present),
    checked: a rho exactly when there is advice, a boolean correction (default true)."""
    n = _advisors(item["advisors"], source, where + "advisors", pool_size)
    rho = item.get("rho")
    if n == 0:
        if rho is not None:
            raise StudyFileError(source, where + "rho", "a curve without advice (advisors = 0) takes no rho")
    elif rho is None:
        raise StudyFileError(source, where + "rho", "is missing: advice needs a rho in [0, 1]")
    else:
        rho = _rho(rho, source, where + "rho")
    correction = item.get("correction", True)
    if not isinstance(correction, bool):
        raise StudyFileError(source, where + "correction", f"must be true or false, got {correction!r}")
    return n, rho, correction


def builtin_curves(name: str) -> tuple[Curve, ...]:
    """The curves of a built-in figure (``studies/NAME.toml`` in the package)."""
    source = f"multiadvisor/experiments/studies/{name}.toml"
    text = resources.files(__package__).joinpath("studies", f"{name}.toml").read_text(encoding="utf-8")
    data = tomllib.loads(text)
    _only(data, ("name", "curve"), source, "")
    return parse_curves(data["curve"], source)


# -- field checks ---------------------------------------------------------------------------


def _only(table: dict, allowed: tuple[str, ...], source: str, prefix: str) -> None:
    for key in table:
        if key not in allowed:
            raise StudyFileError(source, prefix + key, f"is not a known field (known: {', '.join(allowed)})")


def _required(table: dict, key: str, source: str, prefix: str) -> Any:
    if key not in table:
        raise StudyFileError(source, prefix + key, "is missing")
    return table[key]


def _table(data: dict, key: str, source: str, required: bool = False) -> dict:
    if key not in data:
        if required:
            raise StudyFileError(source, key, f"is missing: the study needs a [{key}] table")
        return {}
    if not isinstance(data[key], dict):
        raise StudyFileError(source, key, f"must be a [{key}] table")
    return data[key]


def _as_list(value: Any) -> list:
    return list(value) if isinstance(value, list) else [value]


def _word(value: Any, source: str, field: str) -> str:
    if not isinstance(value, str) or not value or not all(ch.isalnum() or ch in "_-." for ch in value):
        raise StudyFileError(source, field, f"must be a non-empty word of letters, digits, '_', '-' or '.', got {value!r}")
    if value.startswith("."):  # the study's figures and folders are named after it: hidden files
        raise StudyFileError(source, field, f"must not begin with '.', got {value!r}")
    return value


def _integer(value: Any, source: str, field: str, low: int | None = None, high: int | None = None) -> int:
    if not isinstance(value, int) or isinstance(value, bool):
        raise StudyFileError(source, field, f"must be an integer, got {value!r}")
    if low is not None and value < low:
        raise StudyFileError(source, field, f"must be at least {low}, got {value}")
    if high is not None and value > high:
        raise StudyFileError(source, field, f"must be at most {high}, got {value}")
    return value


def _rho(value: Any, source: str, field: str) -> float:
    try:
        return check_rho(value)
    except TypeError:
        raise StudyFileError(source, field, f"must be a number in [0, 1], got {value!r}") from None
    except ValueError:
        raise StudyFileError(source, field, f"must lie in [0, 1], got {value!r}") from None


def _advisors(value: Any, source: str, field: str, pool_size: int | None) -> int | str:
    if value == "best":
        return "best"
    if not isinstance(value, int) or isinstance(value, bool) or value < 0:
        raise StudyFileError(source, field, f"must be 0 (no advice), a number of advisors or \"best\", got {value!r}")
    if pool_size is not None and value > pool_size:
        raise StudyFileError(source, field, f"{value} advisors is more than the pool's {pool_size}")
    return value


