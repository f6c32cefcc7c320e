"""A formula suite: one table of formula x method over shared base episodes.

A suite file (TOML) lists formulas::

    [[spec]]
    name = "tilt-deg"                 # the run folder's name
    formula = "G(can_tilt_deg < 5)"
    anchor = "chunk"                  # optional: "episode" for whole-episode wishes
    guide_during = "transport"        # optional: guide only in a phase of the task's (default: the run's)
    conflict = false                  # optional: the formula is known to work against the task
    why = "the paper's wish"          # optional: one line for the table

The base policy runs once (``OUT/base``) and every episode of it is scored against every
formula; every other method runs once per formula (``OUT/<name>``), scored against its own.
Each formula's primary reading is the receding one, or the episode one for
``anchor = "episode"``. The table is ``OUT/<file's stem>.md`` (``specs.md`` for ``specs.toml``):
a second suite file over some of the same formulas, run into the same OUT with other methods
and ``--resume``, gets its own table with base's episodes. The suite's table flags the formulas whose guidance lost success
against base (a conflict with the task) or did not reach 95% satisfaction.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path

import stl
from diffsim_guide import jsonio
from diffsim_guide.types import GuidanceConfig
from eval.report import chunk_counts, declined_text, label, vacuity_rose, vacuous, vs_base
from eval.scoring import rate


@dataclass(frozen=True)
class SuiteSpec:
    name: str
    formula: str
    anchor: str = "chunk"
    guide_during: str | None = None  # None: the run's (--guide-during)
    conflict: bool = False
    why: str = ""

    @property
    def reading(self) -> str:
        return "episode" if self.anchor == "episode" else "receding"


def load_suite(path, signals: set[str], phases: tuple = ()) -> list[SuiteSpec]:
    """The suite's formulas, every one parsed and its signals checked (a clear error before
    any episode)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8-sig"))  # a byte-order mark is not TOML's, but harmless
    except FileNotFoundError:
        raise FileNotFoundError(f"--spec-file {path}: no such file") from None
    except IsADirectoryError:
        raise ValueError(f"--spec-file {path} is a directory: give the TOML file") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"--spec-file {path}: not valid TOML: {e}") from None
    entries = data.get("spec")
    if not isinstance(entries, list) or not entries:
        raise ValueError(f"--spec-file {path}: no [[spec]] entries")
    out = []
    for i, e in enumerate(entries):
        where = f"--spec-file {path}, spec {i + 1}"
        unknown = set(e) - {"name", "formula", "anchor", "guide_during", "conflict", "why"}
        if unknown or "name" not in e or "formula" not in e:
            raise ValueError(f"{where}: needs name and formula (and optionally anchor, guide_during, conflict, why); "
                             f"unknown keys {sorted(unknown)}" if unknown else f"{where}: needs name and formula")
        types = {"name": str, "formula": str, "anchor": str, "guide_during": str, "conflict": bool, "why": str}
        wrong = [k for k, t in types.items() if k in e and not isinstance(e[k], t)]
        if wrong:
            k = wrong[0]
            raise ValueError(f"{where}: {k} must be a {'boolean (true or false)' if types[k] is bool else 'string'}, "
                             f"got {e[k]!r}")
        s = SuiteSpec(e["name"], e["formula"], e.get("anchor", "chunk"), e.get("guide_during"),
                      e.get("conflict", False), e.get("why", ""))
        if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", s.name) or s.name == "base" or ".." in s.name:
            raise ValueError(f"{where}: name {s.name!r} must start with a letter or digit and hold only letters, digits, "
                             "'-', '_' or '.' (no '..'), not 'base'")
        if s.anchor not in ("chunk", "episode"):
            raise ValueError(f"{where}: anchor must be 'chunk' or 'episode', got {s.anchor!r}")
        if s.guide_during not in (None, "always", *phases):
            raise ValueError(f"{where}: guide_during must be 'always' or one of the task's phases {tuple(phases)}, "
                             f"got {s.guide_during!r}")
        try:
            missing = sorted(stl.parse(s.formula).signals - signals)
        except stl.STLSyntaxError as err:
            raise ValueError(f"{where} ({s.name}): {err}") from None
        if missing:
            raise ValueError(f"{where} ({s.name}): unknown signal(s) {missing}; the task has {sorted(signals)}")
        out.append(s)
    names = [s.name for s in out]
    if len(set(names)) != len(names):
        raise ValueError(f"--spec-file {path}: names repeat")
    if len({s.formula for s in out}) != len(out):
        raise ValueError(f"--spec-file {path}: formulas repeat")
    return out


def base_config(config, suite: list[SuiteSpec]):
    """The base run's configuration: the suite's first formula, every other one scored; the
    options that act only on guided or ranked chunks (the judge's, rank's task rule) at their
    defaults, since base's episodes do not depend on them: one base folder serves every such run."""
    formulas = [s.formula for s in suite]
    plain = GuidanceConfig()
    guidance = replace(config.guidance, judge_samples=plain.judge_samples, judge_during=plain.judge_during,
                       rank_keeps_task=plain.rank_keeps_task)
    return replace(config, spec=formulas[0], score=tuple(formulas[1:]), guidance=guidance)


def formula_config(config, s: SuiteSpec):
    """The configuration of one formula's guided runs: its formula, anchor and phase."""
    return replace(config, spec=s.formula, score=(), guide_during=s.guide_during or config.guide_during,
                   guidance=replace(config.guidance, anchor=s.anchor))


def run_suite(task, config, suite: list[SuiteSpec], methods: list[str], seeds: list[int], out, run, horizon: int,
              name: str = "suite") -> dict:
    """Run the suite: ``run(config, methods, out_dir) -> episodes`` runs one evaluation (the
    caller's ``run_evaluation`` with its workers and resume) and returns every episode of that
    folder, so that a method added later to the same OUT (``--resume``) joins the table. Base
    episodes already in ``OUT/base`` are used when base is not asked for. Writes
    ``OUT/<name>.md`` and ``OUT/<name>.json``; returns the summary."""
    from eval.store import exists, read_episodes

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    formulas = [s.formula for s in suite]
    episodes = {}
    if "base" in methods:
        episodes["base"] = run(base_config(config, suite), ["base"], out / "base")
    elif exists(out / "base" / "episodes.jsonl"):
        episodes["base"] = [e for e in read_episodes(out / "base" / "episodes.jsonl")
                            if all(f in e.get("scores", {}) for f in formulas)]
    others = [m for m in methods if m != "base"]
    for s in suite:
        if others:
            episodes[s.name] = run(formula_config(config, s), others, out / s.name)
    summary = summarize_suite(suite, episodes, task, seeds, horizon)
    (out / f"{name}.json").write_text(jsonio.dumps(summary, indent=1))
    (out / f"{name}.md").write_text(suite_table(summary) + "\n")
    return summary


def summarize_suite(suite: list[SuiteSpec], episodes: dict, task, seeds, horizon: int) -> dict:
    """Per formula, per method: the primary reading (rate, interval, count), both readings,
    success, the task's violation column, declined chunks, and the paired comparison with base."""
    seeds = set(seeds)
    task_rates = list(task.episode_rates())  # the task's own per-episode booleans (Can: the tilt violations)
    base = [e for e in episodes.get("base", []) if e["seed"] in seeds]
    rows = []
    for s in suite:
        runs = {"base": base} if base else {}
        for e in episodes.get(s.name, []):
            if e["seed"] in seeds and e["method"] != "base":
                runs.setdefault(e["method"], []).append(e)
        ok = lambda e: e["scores"][s.formula][s.reading]["satisfied"]  # noqa: E731
        cells = {}
        for m, es in runs.items():
            es = sorted(es, key=lambda e: e["seed"])
            c = {"reading": rate(ok(e) for e in es),
                 "receding": rate(e["scores"][s.formula]["receding"]["satisfied"] for e in es),
                 "episode": rate(e["scores"][s.formula]["episode"]["satisfied"] for e in es),
                 "success": rate(e["success"] for e in es)}
            c.update({k: rate(e[k] for e in es) for _, k in task_rates})
            c.update(chunk_counts(es))
            vac = [vacuous(e["scores"][s.formula], s.reading) for e in es]
            if es and all(v is not None for v in vac):
                c["vacuous"] = rate(vac)
            if m != "base" and base:
                c["vs_base"] = vs_base(base, es, ok, lambda e: vacuous(e["scores"][s.formula], s.reading))
            evidence = _evidence([e["scores"][s.formula][s.reading] for e in es])
            if evidence:
                c["evidence"] = evidence
            cells[m] = c
        rows.append({"name": s.name, "formula": s.formula, "anchor": s.anchor, "guide_during": s.guide_during,
                     "reading": s.reading,
                     "conflict_expected": s.conflict, "why": s.why, "methods": cells,
                     "flags": _flags(cells)})
    return {"rows": rows, "seeds": sorted(seeds), "task_rates": task_rates, "horizon": horizon}


def _evidence(scores: list[dict]) -> dict | None:
    """What the violated episodes break, in the formula's own reading (``score_episode``): the
    clause most of them break first, in how many, and (receding) the median step it is first
    broken at; the episode reading has no step (a deadline is broken at its end)."""
    firsts = [r.get("first_violation", r.get("violation")) for r in scores]
    firsts = [f for f in firsts if f]
    if not firsts:
        return None
    clauses = [f["clause"] for f in firsts]
    top = max(set(clauses), key=lambda c: (clauses.count(c), c))
    steps = sorted(f["step"] for f in firsts if f["clause"] == top and "step" in f)
    return {"clause": top, "episodes": clauses.count(top), "violated": len(firsts),
            "median_step": steps[len(steps) // 2] if steps else None}


def _flags(cells: dict) -> dict:
    """method -> what the table says of it: 'lost success' (a conflict with the task: guidance
    broke more seeds' success than it fixed, exact McNemar p < 0.1, or success more than 2
    points below base) and 'below 95%' (the formula's reading under 95%)."""
    out = {}
    base_succ = cells.get("base", {}).get("success", {}).get("rate", math.nan)
    for m, c in cells.items():
        if m == "base":
            continue
        f = []
        v = c.get("vs_base", {}).get("success")
        if (v and v["broke"] > v["fixed"] and v["p"] < 0.1) or c["success"]["rate"] < base_succ - 0.02:
            f.append("lost success")
        if c["reading"]["rate"] < 0.95:
            f.append("below 95%")
        if vacuity_rose(c.get("vs_base")):
            f.append("vacuity rose")
        out[m] = f
    return out


def _pct(r: dict) -> str:
    if not r or not r["n"]:
        return "-"
    lo, hi = r["ci"]
    return f"{100 * r['rate']:.0f} [{100 * lo:.0f}, {100 * hi:.0f}]"


def suite_table(summary: dict) -> str:
    """formula x method: the formula's reading, success, the task's tilt violations, declined
    chunks, the paired comparison with base and the flags."""
    methods = []
    for r in summary["rows"]:
        methods += [m for m in r["methods"] if m not in methods]
    rates = summary["task_rates"]
    lines = ["| Formula | Reading | Method | Satisfied (%) | Vacuous (%) | Success (%) |" + "".join(f" {h} |" for h, _ in rates)
             + " Declined chunks | vs base (formula) | Flags |",
             "|---|---|---|---|---|---|" + "---|" * len(rates) + "---|---|---|"]
    for r in summary["rows"]:
        for m in methods:
            c = r["methods"].get(m)
            if c is None:
                continue
            v = c.get("vs_base", {}).get("formula")
            paired = f"+{v['fixed']}/-{v['broke']}, p={v['p']:.2g}" if v else "-"
            flags = ", ".join(r["flags"].get(m, [])) or "-"
            ev = c.get("evidence")
            if ev and m != "base" and (r["flags"].get(m) or r["conflict_expected"]):
                at = "" if ev["median_step"] is None else f" from step {ev['median_step']} (median)"
                flags += (f"; broken first by `{ev['clause']}`{at} ({ev['episodes']} of {ev['violated']} "
                          "violated episodes)")
            lines.append(f"| `{r['formula']}` | {r['reading']} | {label(m)} | {_pct(c['reading'])} | {_pct(c.get('vacuous'))} "
                         f"| {_pct(c['success'])} |"
                         + "".join(f" {_pct(c.get(k))} |" for _, k in rates)
                         + f" {declined_text(c)} | {paired} | {flags} |")
    lines += ["", f"Satisfied: the formula's reading (receding: at every chunk start over the next {summary['horizon']} executed "
              "states; episode: over the whole span to success) in percent of episodes [Wilson 95%]. "
              "Flags: 'lost success' where guidance broke more seeds' success than it fixed (exact McNemar "
              "p < 0.1) or fell more than 2 points below base: the formula conflicts with the task. Vacuous: "
              "satisfied only because every implication's antecedent never held (or every until's right side "
              "held at once); '-' for a formula without either. 'vacuity rose' where more seeds became vacuous "
              "against base than stopped (exact McNemar p < 0.1)."]
    return "\n".join(lines)
