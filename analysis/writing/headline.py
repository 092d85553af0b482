"""The headline: ``headline.csv``, what a report says in one place (a record per row by
``kind``: ``fact``, ``verdict``, ``caption``, ``line``, ``figure``; columns in
``analysis/README.md``), and what ``python -m analysis readme`` makes of the committed ones
alone (with ``bench.json`` and ``reports_index.md``): README.md's block between the markers
below and reports/README.md, so no number in them is typed by hand."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pandas as pd

from ..numbers import machines, verdict_records
from ..numbers.errors import AnalysisError
from ..numbers.intervals import IQM_MIN_RUNS
from ..numbers.load import read_meta
from . import hardcore_sections, verdicts
from . import markdown as md

BEGIN = "<!-- begin generated: python -m analysis readme -->"
END = "<!-- end generated -->"
ROOT = Path(__file__).resolve().parents[2]
TEMPLATE = Path(__file__).with_name("reports_index.md")
HEADER = ["claim or question", "arm vs baseline", "tested on (arm - baseline)", "verdict",
          "seeds per arm", "Holm-corrected p", "report"]
INDEX_HEADER = ["report", "command (that made the data)", "budget", "steps per run", "seeds",
                "wall time", "machine", "what it can and cannot tell"]
FACTS = ("command", "budget", "steps", "seeds", "wall time", "machine")
WHOSE = {"the study's claim": 0, "this harness's hypothesis": 0, "question": 1, "comparison": 2}


def template() -> tuple[str, dict[str, tuple[str, str]], str]:
    """The index's opening, each report's (title, what it can tell) and its closing."""
    text = TEMPLATE.read_text(encoding="utf-8")
    head, rest = text.split("<!-- reports:", 1)
    body, tail = rest.split("<!-- after the results -->", 1)
    reports = {}
    for section in re.split(r"^## ", body.split("-->", 1)[1], flags=re.MULTILINE)[1:]:
        heading, _, words = section.partition("\n")
        words = re.sub(r"^superseded by: \S+\n", "", words)  # read by superseded()
        name, _, title = heading.partition(": ")
        reports[name.strip()] = (title.strip(), " ".join(words.split()))
    return head.strip(), reports, tail.strip()


def superseded(found: dict) -> dict[str, str]:
    """The reports of ``found`` that a later one, also in ``found``, supersedes (the index's
    ``superseded by: NAME`` line under a report's heading): their rows leave the README's
    headline, and the index says which report answers them now."""
    text = TEMPLATE.read_text(encoding="utf-8")
    pairs = re.findall(r"^## ([^:\n]+):.*\nsuperseded by: (\S+)$", text, flags=re.MULTILINE)
    return {old.strip(): new for old, new in pairs if old.strip() in found and new in found}


def headlines(root: Path) -> dict[str, pd.DataFrame]:
    """Every committed report's ``headline.csv``, in the index's order, then by name."""
    found = {p.parent.name: pd.read_csv(p, keep_default_na=False, na_values=[""])
             for p in sorted((root / "reports").glob("*/headline.csv"))}
    order = list(template()[1])
    return dict(sorted(found.items(), key=lambda kv: (kv[0] not in order,
                                                     order.index(kv[0]) if kv[0] in order else 0,
                                                     kv[0])))


def _of(h: pd.DataFrame, kind: str) -> pd.DataFrame:
    return h[h["kind"] == kind]


def verdict_cells(r: dict, name: str) -> list[str]:
    """The headline table's row of one verdict record."""
    c = verdicts.cells(r)
    words = r["question"] + (" (this harness's hypothesis)"
                             if r.get("whose") == "this harness's hypothesis" else "")
    return [words, f"`{r['arm']}` vs `{r['baseline']}`", c["tested"], c["verdict"], c["seeds"],
            c["p"], f"[{name}](reports/{name}/README.md)"]


def _bench(root: Path) -> dict | None:
    path = root / "reports" / "bench" / "bench.json"
    return json.loads(path.read_text()) if path.is_file() else None


def _bench_line(bench: dict | None, reports: str = "reports/") -> str:
    """The benchmark in a sentence, its folder linked from ``reports`` (the folder of the
    page it is on, relative to it)."""
    if bench is None:
        return "No benchmark yet (`make bench`)."
    m, variants = bench["machine"], bench["variants"]
    floor = sorted(round(v["pct_of_floor"]) for v in variants)
    c = bench.get("concurrency")
    return md.text("headline-bench", command=bench["command"].strip(), cores=m["cores"],
                   cpu=m["cpu"], torch=m["torch"], low=floor[0], high=floor[-1],
                   rates=", ".join(f"{v['variant']} {v['steps_per_sec']:.1f}" for v in variants),
                   concurrency=f"; {c['n_trials']} concurrent Ray Tune trials: "
                   f"{c['speedup']:.2f}x the steps/s of one" if c else "",
                   link=f"[{reports}bench/]({reports}bench/README.md)")


def _cpu_lines(records: list[tuple[str, object]]) -> list[str]:
    """One line per pair of CPU-model lists, naming its studies."""
    pairs: dict[tuple, list[str]] = {}
    for name, r in records:
        if verdicts.crosses(r) and name not in pairs.setdefault(
                (r["cpu_arm"], r["cpu_baseline"]), []):
            pairs[(r["cpu_arm"], r["cpu_baseline"])].append(name)
    return [md.text("headline-cpus", studies=", ".join(names), arm=arm, baseline=base)
            for (arm, base), names in pairs.items()]


def render_block(root: Path = ROOT) -> str:
    found = headlines(root)
    later = superseded(found)
    records = sorted(((name, r) for name, h in found.items() if name not in later
                      for r in verdicts.records(h, "verdict")),
                     key=lambda x: WHOSE.get(x[1]["whose"], 3))
    rows = [verdict_cells(r, name) for name, r in records]
    table = (md.table(HEADER, rows).splitlines() if rows
             else ["No study report yet (`reports/`)."])
    caption = list(_of(found["walker"], "caption")["text"].fillna("")) if "walker" in found \
        else ["No walker report yet (`reports/walker/`)."]
    sequential = any(r["design"] == "group-sequential" for _, r in records)
    body = [*caption, "", *table, "", *(x for line in _cpu_lines(records) for x in (line, "")),
            md.text("headline-verdicts",
                    sequential="; " + md.text("headline-sequential") if sequential else ""),
            "", _bench_line(_bench(root))]
    return "\n".join([BEGIN, *body, END])


def render_reports_index(root: Path = ROOT) -> str:
    head, reports, tail = template()
    found, bench = headlines(root), _bench(root)
    later = superseded(found)
    rows = []
    for name, h in found.items():
        facts = dict(zip(_of(h, "fact")["question"], _of(h, "fact")["text"], strict=True))
        rows.append([f"[{name}]({name}/README.md)", *(str(facts.get(k, "-")) for k in FACTS),
                     (f"Superseded by [{later[name]}]({later[name]}/README.md). "
                      if name in later else "")
                     + reports.get(name, ("", "See the report's verdicts."))[1]])
    if bench is not None:
        m = bench["machine"]
        rows.append(["[bench](bench/README.md)", f"`{bench['command'].strip()}`", "-", "-", "-",
                     "-", "; ".join(f"{k} {m[k]}" for k in ("cpu", "cores", "torch", "commit")
                                    if k in m), reports.get("bench", ("", ""))[1]])
    rows.sort(key=lambda r: r[0])
    lines = [head, "", *md.table(INDEX_HEADER, rows).splitlines(), "", "## Results", ""]
    for name, h in found.items():
        title = reports.get(name, ("", ""))[0]
        if not title or not len(_of(h, "line")):
            continue
        lines += [f"### {title}", "", *_of(h, "line")["text"].fillna(""),
                  *([""] + [f"- {r['whose'][0].upper()}{r['whose'][1:]}: {verdicts.sentence(r)}"
                            for r in verdicts.records(h, "verdict")
                            if r["whose"] in ("the study's claim", "this harness's hypothesis")]),
                  *(x for r in _of(h, "figure").itertuples()
                    for x in ("", f"![{r.question}]({r.text})")), ""]
    if "components" not in found:
        lines += ["No components report yet (`components/`).", ""]
    lines += ["### Throughput", "", _bench_line(bench, reports=""), "", tail]
    return "\n".join(re.sub(r"\n{3,}", "\n\n", "\n".join(lines)).splitlines()) + "\n"


def _split(text: str) -> tuple[str, str]:
    if BEGIN not in text or END not in text:
        raise AnalysisError(f"README.md has no generated block; add the lines {BEGIN!r} and "
                            f"{END!r}")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return head, tail


def update_all(root: Path = ROOT, check: bool = False) -> list[str]:
    """README.md's block and reports/README.md; the names of those out of date (check) or
    written."""
    stale = []
    for path, new in ((root / "README.md", lambda old: "".join(
            [_split(old)[0], render_block(root), _split(old)[1]])),
                      (root / "reports" / "README.md", lambda _old: render_reports_index(root))):
        old = path.read_text(encoding="utf-8") if path.is_file() else ""
        text = new(old)
        if check and text != old:
            stale.append(path.relative_to(root).as_posix())
        elif not check:
            path.write_text(text, encoding="utf-8")
    return stale


# ---- the records each report writes ----------------------------------------------------


def _records(study, *rows: dict) -> pd.DataFrame:
    """The records of a report of ``study``: its facts (the reports' index's line: command,
    budget, steps, seeds, wall time and machine), then ``rows``."""
    meta, tidy = study.meta or {}, study.tidy
    machine = meta.get("machine") or {}
    if "source" in machine:
        where = machine["source"]
    else:
        where = "; ".join(f"{k} {machines.counted(tidy, k)}" if tidy is not None and k in tidy
                          else f"{k} {machine[k]}" for k in ("cpu", "cores", "torch", "commit")
                          if k in machine or (tidy is not None and k in tidy))
    steps, seeds, wall = meta.get("steps"), meta.get("seeds"), meta.get("wall_time_s")
    values = {
        "command": f"`{meta.get('command', '-').strip()}`",
        "budget": str(meta.get("budget", "-")),
        "steps": md.per_env(md.steps)(steps) if steps is not None else "-",
        "seeds": f"{len(seeds)} ({', '.join(map(str, seeds))})" if seeds else "-",
        "wall time": f"{wall:,.0f} s" if isinstance(wall, (int, float)) else "-",
        "machine": where or "-"}
    return verdict_records.table([*({"kind": "fact", "question": k, "text": v}
                                    for k, v in values.items()), *rows])


def _texts(kind: str, texts: list[str]) -> list[dict]:
    return [{"kind": kind, "text": x} for x in texts]


def study_rows(a, out: str | Path) -> pd.DataFrame:
    """A study report's records: its facts, verdicts and the index's table of its variants."""
    return _records(a.study, *verdict_records.headline(a, Path(out).name), *_study_lines(a, out))


def _study_lines(a, out: str | Path) -> list[dict]:
    folder = Path(out).name
    final = a.aggregates[a.aggregates["metric"] == "final_return"]
    center = "mean" if (final["n"] < IQM_MIN_RUNS).all() else "IQM"
    seq = (a.study.meta or {}).get("sequential")
    counts = [len(s) for s in seq["looks"][-1]["seeds"].values()] if seq else []
    seeds = (f"{min(counts)}{f' to {max(counts)}' if max(counts) != min(counts) else ''} "
             "seeds (group-sequential)" if seq else f"{a.scores['seed'].nunique()} seeds")
    over = ("mean over seeds (the IQM of fewer than 4 runs is the mean)" if center == "mean"
            else "IQM over seeds")
    thr = f"{a.options.threshold:g}"
    lines = [md.text("index-study", seeds=seeds, steps=f"{int(a.scores['last_step'].max()):,}",
                     folder=folder, final=a.scores.attrs["final_definition"], over=over), ""]
    rows = []
    versus = a.comparisons[a.comparisons["metric"] == "final_return"].set_index(["env", "variant"])
    for r in final.itertuples():
        runs = a.scores[(a.scores["env"] == r.env) & (a.scores["variant"] == r.variant)]
        stayed = runs["frac_above_after"].median()
        diff, p = "baseline", "-"
        if (r.env, r.variant) in versus.index:
            c = versus.loc[(r.env, r.variant)]
            diff, p = md.with_ci(c, "diff", sign=True), md.p2(c["p_holm"])
        rows.append([r.env, r.variant, md.with_ci(r._asdict(), "iqm"),
                     f"{int(runs['reached_threshold'].sum())}/{len(runs)}",
                     "-" if pd.isna(stayed) else f"{stayed:.2f}", diff, p])
    lines += md.table([
        "env", "variant", f"{center} final return", f"runs reaching {thr}",
        f"median fraction of later evals >= {thr}", f"vs baseline: {center} difference",
        "Holm-corrected p (Welch)"], rows).splitlines()
    crossing = machines.crossing(a.scores, a.baseline)
    if crossing:
        envs = {env for env, _ in crossing}
        sides = [(v, e) for e, v in a.scores[["env", "variant"]].drop_duplicates()
                 .itertuples(index=False) if e in envs]
        lines += ["", md.text("index-cpus", sides="; ".join(
            f"{v} on {', '.join(machines.cpu_models(a.scores, v, e))}" for v, e in sides))]
    return _texts("line", lines) + [{"kind": "figure", "question": f"{folder} learning curves",
                                     "text": f"{folder}/figures/learning_curves_steps.png"}]


def walker_rows(w, out: str | Path, milestones: str) -> pd.DataFrame:
    """The walker report's records: its facts, README's GIF caption, the index's seeds (the
    ``milestones`` table the report gives)."""
    folder, thr = Path(out).name, f"{w.threshold:g}"
    m = w.milestones
    gif = read_meta(out, "gif.json")
    reached = m[m["train_mean_reached"].astype(bool)]
    which = (f"{len(reached)} of {len(m)} seeds" if len(reached) < len(m)
             else "both seeds" if len(m) == 2 else f"all {len(m)} seeds")
    learned = (f"the 100-episode training mean of {which} reached {thr}, after "
               + " and ".join(f"{int(e):,}" for e in reached["episodes_to_train_mean"])
               + " episodes" if len(reached) else
               f"no seed's 100-episode training mean reached {thr}")
    caption = [] if gif is None else [
        f"![the trained walker](reports/{folder}/{gif['gif']})", "",
        md.text("headline-walker-caption", variant=w.variant, env=w.env, seed=gif["seed"],
                ret=f"{gif['return']:.1f}", length=f"{gif['length']:,}", learned=learned,
                folder=folder)]
    lines = [md.text("index-walker", variant=w.variant, env=w.env, n=len(m), thr=thr,
                     folder=folder), "", *milestones.splitlines(), "",
             md.text("index-walker-study")]
    return _records(w.study, *_texts("caption", caption), *_texts("line", lines),
                    {"kind": "figure", "question": "evaluation curves",
                     "text": f"{folder}/figures/evaluations.png"})


def hardcore_rows(h, out: str | Path) -> pd.DataFrame:
    """The Hardcore report's records: its facts and the index's runs. Its question has no
    verdict row: two runs per arm make no test, and the Hardcore BC study that supersedes it
    (``reports_index.md``) tests it."""
    return _records(h.study, *_texts("line", _hardcore_lines(h, Path(out).name)))


def _hardcore_lines(h, folder: str) -> list[str]:
    arms = " and ".join(f"`{v}`" for v in h.variants)
    lines = [md.text("index-hardcore-runs", arms=arms, env=h.study.tidy["env"].iloc[0],
                     seeds=h.progress["seed"].nunique(), folder=folder), "",
             *hardcore_sections.progress_table(h).splitlines(), ""]
    for o in (h.falls.outcomes.itertuples() if h.falls is not None else []):
        lines.append(f"- {o.variant}, {o.actor} actors on {o.episodes} fixed courses: finished "
                     f"{o.finished_rate:.2f}, fell {o.fell_rate:.2f}, median "
                     f"{o.distance_median:.2f} of the course reached.")
    return lines + ["", md.text("index-hardcore")]
