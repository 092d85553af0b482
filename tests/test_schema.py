"""The one schema every writer and reader of results shares (``algos/schema.py``)."""

from __future__ import annotations

import json
import subprocess
import sys
import typing
from pathlib import Path

import pandas as pd
import pytest

from algos import schema
from analysis.numbers.errors import AnalysisError
from analysis.numbers.load import read_meta, validate_tidy

ROOT = Path(__file__).resolve().parents[1]


def test_the_schema_loads_without_torch_pandas_or_another_module_of_the_project():
    # The components' declarations name the progress columns; they are torch-free too.
    code = ("import sys, algos.schema; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('torch', 'pandas', 'numpy', 'ray', 'ablations', 'analysis') "
            "or (m.startswith('algos.') and m != 'algos.schema' "
            "and not m.startswith('algos.components'))))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"


def test_a_run_has_one_name_everywhere():
    assert schema.run_name("td3", "BipedalWalker-v3", 0) == "td3/BipedalWalker-v3/s0"
    # the name the committed configs.json files key their trials by
    configs = json.loads((ROOT / "reports/init/parts/arms/configs.json").read_text())
    for name, cfg in configs.items():
        study_variant = name.split("/")[0]  # e.g. init=default; cfg["variant"] is the preset
        assert schema.run_name(study_variant, cfg["env"], cfg["seed"]) == name


def test_the_meta_keys_cover_every_committed_meta_json():
    keys = set(typing.get_type_hints(schema.StudyMeta))
    for path in sorted((ROOT / "reports").glob("**/meta.json")):
        extra = set(json.loads(path.read_text())) - keys
        assert not extra, f"{path.relative_to(ROOT)} has keys the schema lacks: {sorted(extra)}"


def test_meta_json_is_written_with_its_version_first():
    text = schema.meta_text({"study": "init", "schema_version": 0, "seeds": [0]})
    assert list(json.loads(text)) == ["schema_version", "study", "seeds"]
    assert json.loads(text)["schema_version"] == schema.SCHEMA_VERSION
    assert text.endswith("}\n")


def test_meta_written_before_versions_reads_as_version_1():
    assert schema.schema_version({"study": "init"}) == 1
    assert schema.newer_schema({"study": "init"}) is None
    assert schema.newer_schema({"schema_version": schema.SCHEMA_VERSION}) is None


def test_a_newer_meta_json_is_refused_in_one_line(tmp_path):
    (tmp_path / "meta.json").write_text(json.dumps({"schema_version": 7, "study": "init"}))
    with pytest.raises(AnalysisError) as err:
        read_meta(tmp_path)
    assert str(err.value) == (f"{tmp_path}/meta.json: meta.json has schema_version 7; this code "
                              "reads versions up to 1 (update walkbench)")


def test_a_tidy_table_needs_exactly_the_required_columns():
    row = {c: [0] for c in schema.TIDY_REQUIRED} | {"study": ["s"], "variant": ["td3"],
                                                     "env": ["BipedalWalker-v3"]}
    tidy, _ = validate_tidy(pd.DataFrame(row))
    assert set(tidy.columns) >= set(schema.TIDY_REQUIRED)
    missing = {c: [0] for c in schema.TIDY_REQUIRED if c != "eval_return_mean"}
    with pytest.raises(AnalysisError, match="eval_return_mean"):
        validate_tidy(pd.DataFrame(missing))
