"""README.md's headline and reports/README.md, made from the committed reports'
``headline.csv`` files alone (the benchmark's ``bench.json``) and the index's text,
``reports_index.md`` beside this module. ``python -m analysis readme`` rewrites the block
between the two markers below in README.md and writes reports/README.md; ``--check``
exits 1 when either differs (a test runs it), so no number in them is typed by hand."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pandas as pd

from ..numbers.errors import AnalysisError
from . import markdown as md
from . import verdicts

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
        name, _, title = heading.partition(": ")
        reports[name.strip()] = (title.strip(), " ".join(words.split()))
    return head.strip(), reports, tail.strip()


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


def _bench_line(bench: dict | None) -> str:
    if bench is None:
        return "No benchmark yet (`make bench`)."
    m, variants = bench["machine"], bench["variants"]
    floor = sorted(round(v["pct_of_floor"]) for v in variants)
    line = (f"Throughput, `{bench['command'].strip()}` on {m['cores']} cores ({m['cpu']}, torch "
            f"{m['torch']}), env steps/s: "
            + ", ".join(f"{v['variant']} {v['steps_per_sec']:.1f}" for v in variants)
            + f" ({floor[0]}-{floor[-1]}% of the compute floor")
    if c := bench.get("concurrency"):
        line += f"; {c['n_trials']} concurrent Ray Tune trials: {c['speedup']:.2f}x the steps/s of one"
    return line + "; [reports/bench/](reports/bench/README.md))."


def _bench_lines(bench: dict | None) -> list[str]:
    if bench is None:
        return ["No benchmark yet (`make bench`)."]
    m = bench["machine"]
    lines = [f"`{bench['command'].strip()}` on {m['cores']} cores ({m['cpu']}, torch {m['torch']}, "
             f"commit {m['commit']}; [bench/](bench/README.md)):", "", *md.table_of([
                 ("variant", "variant"), ("env steps/s", lambda v: f"{v['steps_per_sec']:.1f}"),
                 ("ms per update", lambda v: f"{v['ms_per_update']:.2f}"),
                 ("floor ms per step", lambda v: f"{v['floor_ms']:.2f}"),
                 ("% of floor", lambda v: f"{v['pct_of_floor']:.0f}%")],
                 bench["variants"]).splitlines()]
    if c := bench.get("concurrency"):
        lines += ["", f"{c['n_trials']} concurrent Ray Tune trials of {c['variant']}: "
                  f"{c['concurrent_steps_per_sec']:.1f} env steps/s against "
                  f"{c['alone_steps_per_sec']:.1f} alone ({c['speedup']:.2f}x)."]
    return lines


def _cpu_lines(records: list[tuple[str, object]]) -> list[str]:
    """One line per pair of CPU-model lists, naming its studies."""
    pairs: dict[tuple, list[str]] = {}
    for name, r in records:
        if verdicts.crosses(r) and name not in pairs.setdefault(
                (r["cpu_arm"], r["cpu_baseline"]), []):
            pairs[(r["cpu_arm"], r["cpu_baseline"])].append(name)
    return [f"CPUs differ: in {', '.join(names)}, the arm ran on {arm} and the baseline on "
            f"{base}; a run repeats exactly only on its own CPU model, so the machine changes "
            "along with the arm." for (arm, base), names in pairs.items()]


def render_block(root: Path = ROOT) -> str:
    found = headlines(root)
    records = sorted(((name, r) for name, h in found.items() for r in verdicts.records(h, "verdict")),
                     key=lambda x: WHOSE.get(x[1]["whose"], 3))
    rows = [verdict_cells(r, name) for name, r in records]
    table = (md.table(HEADER, rows).splitlines() if rows
             else ["No study report yet (`reports/`)."])
    caption = list(_of(found["walker"], "caption")["text"].fillna("")) if "walker" in found \
        else ["No walker report yet (`reports/walker/`)."]
    sequential = any(r["design"] == "group-sequential" for _, r in records)
    body = [*caption, "", *table, "", *(x for line in _cpu_lines(records) for x in (line, "")),
            "Supported or contradicted only where the Holm-corrected p (over each report's "
            "one family of tests) is below 0.05; otherwise not decidable, or not significant, "
            "at these seeds" + ("; a group-sequential study's verdict is its design's, at the "
                                "look that closed the comparison (its report gives every look)"
                                if sequential else "")
            + ". Every study's table, curves and the walker's milestones: "
            "[reports/README.md](reports/README.md).", "", _bench_line(_bench(root))]
    return "\n".join([BEGIN, *body, END])


def render_reports_index(root: Path = ROOT) -> str:
    head, reports, tail = template()
    found, bench = headlines(root), _bench(root)
    rows = []
    for name, h in found.items():
        facts = dict(zip(_of(h, "fact")["question"], _of(h, "fact")["text"], strict=True))
        rows.append([f"[{name}]({name}/README.md)", *(str(facts.get(k, "-")) for k in FACTS),
                     reports.get(name, ("", "See the report's verdicts."))[1]])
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
    lines += ["### Throughput", "", *_bench_lines(bench), "", tail]
    return "\n".join(re.sub(r"\n{3,}", "\n\n", "\n".join(lines)).splitlines()) + "\n"


def _split(text: str) -> tuple[str, str]:
    if BEGIN not in text or END not in text:
        raise AnalysisError(f"README.md has no generated block; add the lines {BEGIN!r} and {END!r}")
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
