"""algos/README.md's flags table is generated from TD3Config and cannot drift from it."""

import dataclasses
import re

import pytest

from algos.config import TD3Config
from algos.tools import flags


def _table_flags(text: str) -> list[str]:
    """The first flag named in each row of the README's generated table."""
    table = text.split(flags.BEGIN, 1)[1].split(flags.END, 1)[0]
    rows = [line for line in table.splitlines() if line.startswith("| `--")]
    return [row.split("`")[1] for row in rows]


def test_the_committed_table_is_current():
    assert flags.main(["--check"]) == 0


def test_every_config_field_has_a_row_with_its_help():
    text = flags.README.read_text(encoding="utf-8")
    named = _table_flags(text)
    for f in dataclasses.fields(TD3Config):
        flag = "--" + f.name.replace("_", "-")
        assert flag in named, f"{f.name} has no row in algos/README.md's flags table"
        assert f.metadata.get("help"), f"{f.name} has no help text"
    for flag in ("--out", "--resume", "--no-progress", "--tensorboard"):
        assert flag in named


def test_a_missing_or_stale_row_fails_the_check(tmp_path, monkeypatch, capsys):
    current = flags.README.read_text(encoding="utf-8")
    readme = tmp_path / "README.md"
    monkeypatch.setattr(flags, "README", readme)
    without_warmup = "\n".join(line for line in current.splitlines()
                               if not line.startswith("| `--warmup` |")) + "\n"
    stale_default = current.replace("| `--tau` | `0.005` |", "| `--tau` | `0.01` |")
    assert stale_default != current
    for text in (without_warmup, stale_default):
        readme.write_text(text, encoding="utf-8")
        assert flags.main(["--check"]) == 1
        assert "out of date; run python -m algos.tools.flags" in capsys.readouterr().err
    readme.write_text(without_warmup, encoding="utf-8")
    assert "--warmup" not in _table_flags(readme.read_text())
    assert flags.main([]) == 0  # rewriting restores the row
    assert readme.read_text(encoding="utf-8") == current


def test_defaults_are_written_as_the_flags_take_them():
    rows = {flag: default for flag, default, _ in flags.config_rows()}
    assert rows["`--hidden`"] == "`400 300`"
    assert rows["`--lr`"] == "`0.0003`"
    assert rows["`--reward-shaping` / `--no-reward-shaping`"] == "`on`"
    assert rows["`--fork` / `--no-fork`"] == "the variant's"
    assert rows["`--max-episode-steps`"] == "the env's"


def test_a_pipe_in_a_meaning_does_not_split_the_row():
    table = flags.render_table()
    [bc_alpha] = [line for line in table.splitlines() if line.startswith("| `--bc-alpha` |")]
    assert len(re.findall(r"(?<!\\)\|", bc_alpha)) == 4 and "mean\\|Q\\|" in bc_alpha


def test_a_readme_without_markers_is_refused():
    with pytest.raises(ValueError, match="no flags table markers"):
        flags.with_table("# a README without the table\n")
