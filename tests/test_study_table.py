"""ablations/README.md's studies table is generated from the studies and cannot drift."""

import pytest

from ablations import study_table
from ablations.studies import STUDIES


def test_the_committed_table_is_current():
    assert study_table.main(["--check"]) == 0


def test_every_study_and_study_file_has_a_row(tmp_path, monkeypatch, capsys):
    table = study_table.render_table()
    for name in STUDIES:
        assert f"| `{name}` |" in table
    assert "| `bc-filter` | `algos/components/bc.py` |" in table
    assert "| `hardcore-bc` | `studies/hardcore-bc.toml` |" in table
    readme = tmp_path / "README.md"
    monkeypatch.setattr(study_table, "README", readme)
    current = (study_table.Path(study_table.__file__).parent / "README.md").read_text()
    readme.write_text("\n".join(line for line in current.splitlines()
                                if not line.startswith("| `bc-filter` |")) + "\n")
    assert study_table.main(["--check"]) == 1
    assert "out of date; run python -m ablations.study_table" in capsys.readouterr().err
    assert study_table.main([]) == 0 and readme.read_text() == current


def test_a_readme_without_markers_is_refused():
    with pytest.raises(ValueError, match="no studies table markers"):
        study_table.with_table("# no table\n")
