"""The studies table of ``ablations/README.md``, generated: ``python -m ablations.study_table``
(``make readme``).

One row per built-in study (a declared component's included) and per committed study file,
with its factor columns, variants and runs per budget on the paper's two envs. The table sits
between the two markers below; ``--check`` exits 1 when it is out of date, and
``tests/test_study_table.py`` runs that check, so the table cannot drift from the studies.
"""

from __future__ import annotations

import sys
from pathlib import Path

from ablations.budgets import BUDGETS
from ablations.studies import STUDIES, PlanError, run_counts
from algos import components
from algos.cli import OneLineParser, write_generated

README = Path(__file__).resolve().parent / "README.md"
BEGIN = "<!-- begin generated: python -m ablations.study_table -->"
END = "<!-- end generated studies -->"


def _row(study, kind: str) -> str:
    counts = run_counts(study)
    union = study.name == "all"
    factors = "all of the above" if union else ", ".join(f"`{f}`" for f in study.factors)
    variants = (f"the {len(study.variants)} distinct configs of every built-in study" if union
                else ", ".join(f"`{v}`" for v in study.variant_names))
    return (f"| `{study.name}` | {kind} | {factors} | {variants} | "
            + " | ".join(str(counts[b]) for b in BUDGETS) + " |")


def render_table() -> str:
    from ablations.user_studies import STUDY_FOLDER, committed_files, read_study_file

    lines = ["| study | defined in | factor column(s) | variants (first = baseline) | "
             + " | ".join(BUDGETS) + " |", "|---|---|---|---|" + "---:|" * len(BUDGETS)]
    declared = {s.name: c.name for c in components.COMPONENTS for s in c.studies}
    lines += [_row(st, f"`algos/components/{declared[st.name]}.py`" if st.name in declared
                   else "built in") for st in STUDIES.values()]
    for path in committed_files().values():
        try:
            lines.append(_row(read_study_file(path), f"`{STUDY_FOLDER.name}/{path.name}`"))
        except PlanError as exc:
            raise PlanError(f"study file {path.name} cannot be read: {exc}") from None
    return "\n".join([BEGIN, *lines, END])


def with_table(text: str) -> str:
    if BEGIN not in text or END not in text:
        raise ValueError(f"no studies table markers in the README; add {BEGIN!r} and {END!r}")
    head, rest = text.split(BEGIN, 1)
    return head + render_table() + rest.split(END, 1)[1]


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(prog="python -m ablations.study_table",
                           description="write ablations/README.md's studies table")
    parser.add_argument("--check", action="store_true",
                        help="exit 1 if ablations/README.md's studies table is out of date")
    args = parser.parse_args(argv)
    return write_generated(README, with_table, "ablations/README.md's studies table",
                           "python -m ablations.study_table", args.check)


if __name__ == "__main__":
    sys.exit(main())
