"""The claims report: renders the analysis of a results store (``analysis.analyse``) as
``report.json``, ``report.md`` and each study's figures.

Everything here only formats the analysis' data: every number in ``report.md`` and every
curve in a figure is in ``report.json``, so a test (or a reader) can recompute it from the
store's rows.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

from multiadvisor._paths import write_text
from multiadvisor.experiments import entropy, figures, provenance, rho_map_render, stats
from multiadvisor.experiments.analysis import BUMP_RATE, SAFETY_MEASURES, analyse, figure_slug
from multiadvisor.experiments.claims import CONTRADICTED, HOLDS, NOT_RUN, NOT_SHOWN


def write_report(
    store_path: str | Path,
    out_dir: str | Path,
    studies: Iterable[str | int] | None = None,
    optimal_return: Callable[[tuple[int, int]], float] | str | None = "family",
    n_boot: int = stats.N_BOOT,
    ci: float = 0.95,
    seed: int = 0,
    smoothing: int | None = None,
    worst_return: float | None = None,
) -> Path:
    """Write ``out_dir/report.md``, ``out_dir/report.json`` and the figures; return the
    report.md path. The arguments are ``analysis.analyse``'s."""
    data = analyse(store_path, studies, optimal_return, worst_return, n_boot, ci, seed, smoothing)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for study in data["studies"]:
        draw_study(study, out, data["bootstrap"]["ci"])
    for rho_map in data["maps"]:
        rho_map_render.draw(rho_map, out)
    write_text(out / "report.json", to_json(data))  # atomic: a failed write leaves the earlier report whole
    return write_text(out / "report.md", markdown(data, out))


def draw_study(study: dict, out: Path, ci: float = 0.95) -> list[Path]:
    """Draw the figures of one study's analysis (its ``plots``; ``ci``: their bands' level)."""
    title = f"{study['name']} ({study['family']}, profile {study['profile']}, seed {study['seed']})"
    paths = []
    for name, plot in study["plots"].items():
        if plot["kind"] == "curves":
            quantity = plot["quantity"]
            if quantity == "return":
                ylabel, subtitle = "return", title
            elif quantity == "normalised score":
                ylabel, subtitle = f"normalised score (0: {plot['worst']:g}, 1: optimal)", f"{title}: normalised score"
            else:
                ylabel, subtitle = quantity, f"{title}: moves into a wall"
            paths.append(figures.plot_curves(plot["curves"], out / name, subtitle, ylabel=ylabel,
                                             smoothing=plot["window"], ci=ci))
        elif plot["kind"] == "profile":
            paths.append(figures.plot_profiles(plot["taus"], plot["curves"], out / name,
                                               f"{title}: performance profiles of the runs' normalised scores", ci=ci))
        elif plot["kind"] == "growing":
            paths.append(figures.plot_growing(plot["curves"], out / name, title=f"{title}: growing pool", ci=ci))
    return paths


def to_json(data: dict) -> str:
    """JSON text of the analysis: NaN and inf as null, lists of numbers on one line."""
    text = json.dumps(_finite(data), indent=2)
    return re.sub(r"\[\s+([-+0-9.eE,\snul]+?)\s+\]",
                  lambda m: "[" + ", ".join(x.strip() for x in m.group(1).split(",")) + "]", text) + "\n"


def _finite(value: Any) -> Any:
    """JSON has no NaN/inf: write them as null."""
    if isinstance(value, float):
        return value if np.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def _fmt(x: float | None, digits: int = 1) -> str:
    return "n/a" if x is None or not np.isfinite(x) else f"{x:.{digits}f}"


def _fmt_interval(entry: dict | None, digits: int = 1) -> str:
    if not entry:
        return "n/a"
    return f"{_fmt(entry['value'], digits)} [{_fmt(entry['low'], digits)}, {_fmt(entry['high'], digits)}]"


def _digits(entries: Iterable[dict | None]) -> int:
    """Decimals for returns of the scale of ``entries`` (intervals): 1 where the largest is
    10 or more (Five Rooms, Offices: the committed reports' one decimal), 2 from 1, else 3
    (FrozenLake's returns in [0, 1] would round to nothing)."""
    values = [abs(e[k]) for e in entries if e for k in ("value", "low", "high")
              if e.get(k) is not None and np.isfinite(e[k])]
    largest = max(values, default=10.0)
    return 1 if largest >= 10 else 2 if largest >= 1 else 3


def _embed(names: Iterable[str], out: Path) -> list[str]:
    return [f"![{n}]({n})" for n in names if (out / n).exists()]


def markdown(data: dict, out: Path) -> str:
    """report.md of the analysis ``data``; figures are embedded when they exist in ``out``."""
    boot = data["bootstrap"]
    pct = int(round(100 * boot["ci"]))
    worst = {s["family"]: s["worst_return"] for s in data["studies"] if s.get("worst_return") is not None}
    lines = [
        f"# Advised BDPI on {', '.join(data['families']) or 'no task'}: claims report",
        "",
        f"Generated {data['generated_at']} from `{data['store']}`.",
        "",
        f"- Code version(s): {', '.join(f'`{v}`' for v in data['code_versions']) or 'none'}",
        f"- Total wall time (all runs, done and failed): {data['total_wall_s'] / 3600:.2f} h "
        f"({data['total_wall_s']:.0f} s); total environment steps: {data['total_env_steps']:,}",
        f"- Statistics: {boot['method']}, {boot['n_boot']} resamples, {pct}% intervals, seed {boot['seed']}. "
        "A comparison A > B *holds* when the interval of the difference of means A - B is above 0 "
        "and is *contradicted* when it is below 0, in each case only if the bound also clears 0 by "
        f"{boot['resampling_z']:g} standard errors of the resampling itself (a bound that another "
        "resampling seed could put on the other side of 0 is *not shown*); a claim holds when all "
        "its primary comparisons hold. Where many comparisons are read as a set (a study's safety "
        "table, a rho map's tables), each has a two-sided p-value from the same resamples, and the "
        f"Benjamini-Hochberg procedure holds the set's false discovery rate at a nominal {100 - pct}%: "
        "the comparisons shown that it keeps are marked †; the Benjamini-Yekutieli count beside it "
        "holds under any dependence between them. Percentile intervals of few runs are narrow (of 95 % "
        "intervals of 10 pairs of normal differences, about 10 % miss a zero effect, of 20 pairs 7 %), "
        "and so are the p-values and the counts expected by chance.",
        "- Pairing: run r of every curve of a figure has the same target and seed (and, for equal "
        "advisor counts, the same advisors), so a comparison resamples the pairs with the same "
        "indices for both curves (*paired*); where the runs are not such pairs they are resampled "
        "independently (*unpaired*, with the reason). Where the curves have different run counts, "
        "the paired difference is over the targets both have.",
        "- Beside the means (rliable's statistics): the interquartile mean (IQM, the mean of the "
        "middle 50% of the runs) with its bootstrap interval, and the probability of improvement "
        "P(A > B), the share of (run of A, run of B) pairs where A's run scores higher (ties a half).",
        "- Metrics (per run, then averaged over runs): "
        + "; ".join(data["metrics"].values()) + ".",
        "- Normalised score, where drawn: (return - worst) / (optimal return - worst) per run, worst "
        "being the return of an episode that never reaches the goal"
        + (" (" + ", ".join(f"{k}: {v:g}" for k, v in sorted(worst.items())) + ")" if worst else "")
        + ": 0 for such an episode, 1 for an optimal one (the plain ratio return / optimal is undefined "
        "where the optimal return is 0 and flips sign below it). The performance profiles show, for "
        "each threshold tau, the share of runs whose mean normalised score exceeds it.",
        provenance.header(data["provenance"]),
        "",
    ]
    if data["unknown_studies"]:
        lines += [f"Requested but not in the store: {', '.join(data['unknown_studies'])}.", ""]
    lines += ["## Runs per curve", ""]
    if not data["studies"]:
        lines += ["The store holds no studies.", ""]
    for study in data["studies"]:
        missing = study.get("not_yet_run", {})
        counted = [c for c in study["curves"].values() if c.get("planned")]
        planned = sum(c["planned"] for c in counted) + sum(missing.values())
        done = sum(c["runs"] for c in counted)
        incomplete = f": **incomplete**, {done} of {planned} planned runs done" if done < planned else ""
        lines += [
            f"**{study['name']}** (id {study['id']}, profile `{study['profile']}`, family "
            f"`{study['family']}`, backend `{study['backend']}`, seed {study['seed']}){incomplete}",
            "",
            f"| curve | runs done | failed | episodes | mean return over all episodes [{pct}% CI] | "
            f"IQM [{pct}% CI] | goal reached |",
            "|---|---:|---:|---:|---:|---:|---:|",
        ]
        digits = _digits(c.get("auc") for c in study["curves"].values())
        for label, c in study["curves"].items():
            episodes = f"{c['episodes']}" + (" (cut to shortest)" if c["cut_to_shortest"] else "")
            reached = f"{100 * c['goal_reached']:.1f}%" if c.get("goal_reached") is not None else "n/a"
            runs = f"{c['runs']}" + (f" of {c['planned']}" if c.get("planned") and c["runs"] < c["planned"] else "")
            lines.append(f"| {label} | {runs} | {c['failed']} | {episodes} | "
                         f"{_fmt_interval(c.get('auc'), digits)} | {_fmt_interval(c.get('iqm_auc'), digits)} | "
                         f"{reached} |")
        if missing:
            lines += ["", "Not yet run: " + ", ".join(f"{label} ({n} runs)" for label, n in missing.items())
                      + ". Running the study again computes only the runs it lacks."]
        lines.append("")

    embedded: set[str] = set()  # a study's figures are shown under its first claim only
    held = {study["name"] for study in data["studies"]}
    claims = data["claims"]
    if claims and not any(c["study"] in held or c.get("over_map") for c in claims):
        # a store of other studies (a study file's, say): one line, not five empty claims
        names = ", ".join(dict.fromkeys(c["study"] for c in claims))
        compared = any(study.get("comparisons") for study in data["studies"])
        lines += ["## The paper's claims", "", f"Not run: none of their studies ({names}) is in this "
                  "results store" + ("; its own comparisons follow." if compared else "."), ""]
        claims = []
    for claim in claims:
        lines += [f"## Claim {claim['number']}", "", f"> {claim['text']}", "",
                  f"Study `{claim['study']}`, metric: {claim['metric']}.", ""]
        if not claim["results"]:
            lines += [f"**Not run**: {claim['note']}.", ""] + _over_map_lines(claim)
            continue
        for result in claim["results"]:
            if len(claim["results"]) > 1:
                lines += [f"### {claim['study']}: profile `{result['profile']}`, family "
                          f"`{result['family']}`, seed {result['seed']}", ""]
            lines += _comparison_table(result["comparisons"], pct)
            lines += ["", f"Verdict: **{result['verdict']}**" + (f" ({result['note']})" if result["note"] else ""), ""]
            figs = _embed([f for f in result["figures"] if f not in embedded], out)
            embedded.update(result["figures"])
            if figs:
                lines += figs + [""]
            elif result["figures"]:
                lines += ["Figures: see the first claim on this study.", ""]
        lines += _over_map_lines(claim)

    # the advisors' floors decide rho = 1.0: next to the claims (docs/advisors.md)
    section = entropy.entropy_section(entropy.groups_from_data(data.get("advisor_entropy", [])), out)
    lines += [section] if section else []
    for rho_map in data["maps"]:
        study = next(s for s in data["studies"] if s["id"] == rho_map["study_id"])
        lines += rho_map_render.markdown(rho_map, study.get("safety", {}))
    lines += _safety_section(data)
    lines += _other_sections(data, out)
    lines += provenance.markdown(data["provenance"])
    return "\n".join(lines) + "\n"


def _over_map_lines(claim: dict) -> list[str]:
    """Where the claim holds over the rho of each map study (``rho_map``)."""
    lines = []
    for entry in claim.get("over_map", []):
        if "note" in entry:
            lines += [f"Over the rho map `{entry['study']}`: not evaluated ({entry['note']}).", ""]
            continue
        def rhos(values):
            return "{" + ", ".join(f"{r:g}" for r in values) + "}" if values else "none"
        not_run = entry.get("not_run_for")
        lines += [f"Over the rho map `{entry['study']}` ({entry['text']}): holds at rho in {rhos(entry['holds_for'])}, "
                  f"contradicted at {rhos(entry['contradicted_for'])}, not shown at {rhos(entry['not_shown_for'])}"
                  + (f", not run at {rhos(not_run)}" if not_run else "") + ".", ""]
    return lines


def _pairing(comp: dict) -> str:
    if comp["paired"]:
        return f"(paired, {comp['pairs']} pairs)"
    return f"(unpaired: {comp['unpaired_because']})"


#: a safety comparison's outcome (no advice bumps more than the curve), in the safety table's words
_SAFER = {HOLDS: "safer", CONTRADICTED: "less safe", NOT_SHOWN: "not shown"}
#: the suffix of a curve whose runs are another's, its label made distinct (``runner``: "(as 50 advisors)")
_TWIN = re.compile(r" \(as [^()]*\)$")
#: decimals of a comparison on bumps (the safety table's, a [[compare]] table's): their rate a step is about 0.1
_BUMP_DIGITS = {"bumps": 1, BUMP_RATE: 4}


def counted_rows(safety: dict) -> dict[str, str]:
    """Each curve of a study's safety comparisons to the curve counted for it: itself, or for a
    twin (an advisor count the pool caps: "30 advisors (as 50 advisors)", one set of runs) the
    earlier curve whose label differs from its by that suffix and whose numbers are its."""
    counted: dict[str, str] = {}
    first: dict[str, str] = {}
    for label, measures in safety.items():
        base = first.setdefault(_TWIN.sub("", label), label)
        same = all(measures[key]["diff"] == safety[base][key]["diff"] for key in SAFETY_MEASURES)
        counted[label] = base if same else label
    return counted


def _safer_lines(safety: dict, ci: float, n_boot: int) -> list[str]:
    """The table of a study's safety comparisons (``analysis._safety``): each curve's bumps
    against no advice, per episode over all episodes and over the first 10%, and per step,
    read as a set under the false discovery rate's control (``rho_map_render.as_a_family``)."""
    if not safety:
        return []
    pct = int(round(100 * ci))
    counted = counted_rows(safety)
    read, kept = rho_map_render.as_a_family([safety[label][key] for label in safety if counted[label] == label
                                             for key in SAFETY_MEASURES], ci, n_boot, ("safer", "less safe"))
    twins = sum(counted[label] != label for label in safety)
    if twins:
        read += (f" Curves of the same runs as another (advisor counts the pool caps alike) are counted once: "
                 f"{twins} of the rows.")
    lines = [f"Against no advice: the bumps of no advice less the curve's [{pct}% CI], means over runs; "
             "above 0 the advice saves bumps and the curve is *safer* (the claims' rule for an interval "
             "above 0), below 0 *less safe*. Per step: each run's bumps over its steps (an agent that "
             "reaches its goal sooner has fewer steps to bump in), averaged over runs, where the table "
             "above divides all the runs' bumps by all their steps.", "",
             "| curve | fewer bumps / episode | outcome | fewer bumps / episode, first 10% | outcome | "
             "fewer bumps / step | outcome |",
             "|---|---:|---|---:|---|---:|---|"]
    for label, measures in safety.items():
        cells = []
        for key, (quantity, _) in SAFETY_MEASURES.items():
            comp = measures[key]  # both curves have done runs: ``analysis._safety`` takes no other
            cells += [f"{_fmt_interval(comp['diff'], _BUMP_DIGITS[quantity])} {_pairing(comp)}",
                      _SAFER[comp["outcome"]] + rho_map_render.mark(safety[counted[label]][key], kept)
                      + (f" ({comp['note']})" if comp.get("note") else "")]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return lines + ["", read.strip(), ""]


def _safety_section(data: dict) -> list[str]:
    lines = [
        "## Safety: wall bumps, and the zero fallback",
        "",
        "The paper says advice makes the new agent safer. A bump is a move into a wall or the "
        "grid's edge (the agent stays in place). The zero fallbacks: an acting fallback is a step "
        "acted on the advice alone because the Eq.-4 product of actor and advice vanished; a "
        "correction fallback is an actor update whose Eq.-6 weight fell back. Many fallbacks mean "
        "the advice forbids what the actor wants. Where a study has a curve without advice, each "
        "other curve's bumps are set against it, paired where the runs are pairs.",
        "",
    ]
    stuck = []
    for study in data["studies"]:
        usable = {k: c for k, c in study["curves"].items() if "bumps_per_episode" in c}
        if not usable:
            continue
        lines += [
            f"**{study['name']}** (profile `{study['profile']}`, family `{study['family']}`, seed {study['seed']})",
            "",
            "| curve | bumps / episode [CI] | bumps / episode, first 10% | bumps / step | "
            "acting fallbacks / episode | episodes with an acting fallback | acting fallbacks in all | "
            "correction fallbacks / episode | correction fallbacks in all |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for label, c in usable.items():
            lines.append(
                f"| {label} | {_fmt_interval(c['bumps_per_episode'])} | {_fmt(c['bumps_per_episode_early'])} | "
                f"{_fmt(c['bumps_per_step'], 3)} | {_fmt(c['fallbacks_per_episode'], 2)} | "
                f"{100 * c['episodes_with_fallback']:.1f}% | {c['fallbacks_total']:,} | "
                f"{_fmt(c['correction_fallbacks_per_episode'], 2)} | {c['correction_fallbacks_total']:,} |"
            )
            if c.get("goal_reached") == 0.0:
                stuck.append((study, label, c))
        lines.append("")
        lines += _safer_lines(study.get("safety", {}), data["bootstrap"]["ci"], data["bootstrap"]["n_boot"])
    if stuck:
        lines += [
            "Curves whose agents never reached the goal in any episode: "
            + "; ".join(f"{s['name']} ({s['family']}, {s['backend']}): {label} ({c['fallbacks_per_episode']:.2f} "
                        "acting fallbacks per episode)" for s, label, c in stuck) + ".",
            "",
        ]
        if any(s["backend"] == "tabular" for s, _, _ in stuck):
            lines += [
                "A known mechanism does this with tabular advisors at rho = 1.0: their actors give "
                "most actions a probability near 0 ("
                + ("the advisor-entropy section gives the values" if data.get("advisor_entropy")
                   else "in Five Rooms about 1e-37 in float32 after 60 episodes; this store holds no "
                        "advisor-entropy rows, which `multiadvisor entropy` computes from the checkpoints")
                + "), so the combined advice (Eq. 7) all but forbids actions that, never tried, "
                "keep their initial Q-values and stay greedy; the actor chases an action the agent "
                "almost never takes, and the agent stays far from its goal (its bumps per step, "
                "above, say whether it also pushes against a wall). The fallback counts above show "
                "how often the zero fallback fired while it happened.",
                "",
            ]
    return lines


def _comparison_table(comparisons: list[dict], pct: int) -> list[str]:
    """The Markdown table of comparisons (a claim's, or a study file's [[compare]] tables)."""
    lines = [
        f"| comparison (A > B) | metric | A [{pct}% CI] (runs) | B [{pct}% CI] (runs) | "
        f"A - B [{pct}% CI] | IQM A | IQM B | IQM A - B | P(A > B) | outcome |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    on_returns = [comp for comp in comparisons if comp.get("quantity", "return") == "return"]
    scale = _digits(entry for comp in on_returns for entry in (comp.get("A"), comp.get("B")))
    for comp in comparisons:
        name = f"{comp['a']} > {comp['b']}" + ("" if comp["primary"] else " (secondary)")
        quantity = comp.get("quantity", "return")
        metric = comp["metric"] if quantity == "return" else f"{comp['metric']} of {quantity}"
        digits = scale if quantity == "return" else _BUMP_DIGITS[quantity]
        if comp["outcome"] == NOT_RUN:
            lines.append(f"| {name} | {metric} | | | | | | | | not run ({comp['note']}) |")
            continue
        outcome = comp["outcome"] + (f" ({comp['note']})" if comp.get("note") else "")
        lines.append(
            f"| {name} | {metric} | {_fmt_interval(comp['A'], digits)} ({comp['A']['runs']}) | "
            f"{_fmt_interval(comp['B'], digits)} ({comp['B']['runs']}) | {_fmt_interval(comp['diff'], digits)} "
            f"{_pairing(comp)} | {_fmt_interval(comp['iqm_A'], digits)} | {_fmt_interval(comp['iqm_B'], digits)} | "
            f"{_fmt_interval(comp['iqm_diff'], digits)} | {_fmt_interval(comp['probability_of_improvement'], 2)} | "
            f"{outcome} |"
        )
    return lines


def _compared_lines(study: dict, pct: int) -> list[str]:
    """A study file's own comparisons ([[compare]]), each decided as a claim's comparison is."""
    if not study.get("comparisons"):
        return []
    return (["Its study file's comparisons ([[compare]]), each decided as a claim's comparison is:", ""]
            + _comparison_table(study["comparisons"], pct) + [""])


def _other_sections(data: dict, out: Path) -> list[str]:
    claimed = {c["study"] for c in data["claims"]}
    # per map study, the claims it judges at some rho (every comparison of them run there)
    judged = {m["study"]: [c["number"] for c in m["claims"] if any(p["outcome"] != NOT_RUN for p in c["per_rho"])]
              for m in data["maps"]}
    mapped = {study: numbers for study, numbers in judged.items() if numbers}
    pct = int(round(100 * data["bootstrap"]["ci"]))
    lines: list[str] = []
    for study in data["studies"]:
        heading = (f"## Study {study['name']} (profile `{study['profile']}`, family `{study['family']}`, "
                   f"seed {study['seed']})")
        if study["name"] in claimed:
            if study.get("comparisons"):
                lines += [heading, ""] + _compared_lines(study, pct)
            continue
        if study["name"] in mapped:
            numbers = mapped[study["name"]]
            which = (f"Claim {numbers[0]} of the paper is" if len(numbers) == 1
                     else "Claims " + ", ".join(map(str, numbers[:-1])) + f" and {numbers[-1]} of the paper are")
            checked = f"{which} checked at every rho of this study's map (\"The rho map: {study['name']}\"); its figures:"
        elif study.get("comparisons"):
            checked = "No claim of the paper is checked on this study; its figures:"
        else:
            checked = "No claim is checked on this study; its figures:"
        lines += [heading, ""] + _compared_lines(study, pct) + [checked, ""]
        if "growing" in study:
            lines += ["Growing pool, mean return over all episodes by k (the earlier agents advising each):", ""]
            for label, g in study["growing"]["curves"].items():
                ends = f"{_fmt(g['auc'][0])} at k = {g['k'][0]}"
                if len(g["k"]) > 1:
                    ends += f", {_fmt(g['auc'][-1])} at k = {g['k'][-1]}"
                lines.append(f"- {label}: {ends} ({sum(g['runs'])} runs)")
            lines.append("")
        lines += _embed(study["figures"], out) + [""]
    # measured by ``study`` from the agents' checkpoints (report cannot recompute it): the
    # folder's, where it is this store's
    lines += _zero_shot_lines(data, out)
    # drawn by ``study`` from the agents' checkpoints (report cannot redraw them): those of
    # this store's studies that the folder holds
    prefixes = tuple(f"{figure_slug(s, data['studies'])}_advice_map_" for s in data["studies"])
    maps = sorted(p.name for p in out.glob("*_advice_map_*.png") if p.name.startswith(prefixes))
    if maps:
        lines += ["## Advice maps", "", "Entropy of the combined advice per cell (0: one action, "
                  "2 bits: uniform), furniture and walls dark; the family's marked cells of the target "
                  "outlined (Five Rooms: its doors) and the advisors' as dots.", ""]
        lines += _embed(maps, out) + [""]
    return lines


def _zero_shot_lines(data: dict, out: Path) -> list[str]:
    """The folder's zero-shot table (``multiadvisor zero-shot``, written by ``study``), from its
    ``zero-shot.json``, when that measured this report's store as it is now (the same path,
    relative to the folder or absolute, and ``zero_shot.fingerprint``); a line saying it is out
    of date when the store has changed."""
    import json

    from .store import ResultsStore
    from .zero_shot import FILES, fingerprint
    from .zero_shot import markdown as zero_shot_markdown

    figure, numbers = out / FILES[2], out / FILES[1]
    try:
        measured = json.loads(numbers.read_text(encoding="utf-8"))
        settings, summary = measured["settings"], measured["summary"]
        same = (out / settings["db"]).resolve() == Path(data["store"]).resolve()
    except (OSError, ValueError, KeyError, TypeError):
        return []
    if not same:
        return []
    with ResultsStore.open_existing(data["store"]) as store:
        current = fingerprint(store)
    if settings.get("fingerprint") != current:
        return ["## Advice executed alone", "", f"The folder's `{numbers.name}` is out of date: the store's runs "
                "have changed since it was measured; `multiadvisor zero-shot --db STORE --out DIR` measures "
                "them again.", ""]
    table = zero_shot_markdown(summary, settings["episodes"], settings["seed"], settings["greedy"],
                               Path(settings["db"]).name, measured.get("skipped") or ())
    lines = ["## Advice executed alone", "", table.strip(), "",
             "Measured by `study` from the agents' checkpoints (docs/experiments.md, \"Advice executed alone\"); "
             "`multiadvisor zero-shot --db STORE --out DIR` measures it again.", ""]
    return lines + (_embed([figure.name], out) + [""] if figure.is_file() else [])
