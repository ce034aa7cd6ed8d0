"""The mutation record (benchmarks/mutations.py, docs/testing.md): every wrong-physics patch still applies
to today's source, the record covers every mutation against every physics test file with an unmutated
baseline that passes, each mutation is caught by at least two files, and the page's table is the
record's, so that neither the list nor the table drifts from the code."""

import importlib.util
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def mutations():
    spec = importlib.util.spec_from_file_location("mutations", ROOT / "benchmarks" / "mutations.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["mutations"] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def record(mutations):
    return json.loads(mutations.RECORD.read_text())


def test_every_mutation_applies_to_the_source_as_it_is(mutations):
    assert mutations.check() == []
    assert len({m.name for m in mutations.MUTATIONS}) == len(mutations.MUTATIONS)


def test_a_pattern_not_in_the_source_is_refused(mutations, tmp_path):
    m = mutations.MUTATIONS[0]
    (tmp_path / m.path).parent.mkdir(parents=True)
    (tmp_path / m.path).write_text("nothing of the kind\n")
    problems = mutations.check(tmp_path)
    assert any(p.startswith(f"mutation {m.name}: {m.path} holds") and "0 times" in p for p in problems)


def test_the_record_covers_every_mutation_and_file_and_each_is_caught_twice(mutations, record):
    assert record["files"] == list(mutations.PHYSICS_FILES)
    assert record["baseline"] == {f: "passed" for f in mutations.PHYSICS_FILES}
    assert list(record["mutations"]) == [m.name for m in mutations.MUTATIONS]
    for name, outcomes in record["mutations"].items():
        assert set(outcomes) == set(mutations.PHYSICS_FILES), name
        assert len(mutations.catching(record, name)) >= 2, f"{name} is caught by fewer than two files"


def test_the_pages_table_is_the_records(mutations, record):
    text = mutations.PAGE.read_text()
    table = text.split(mutations.BEGIN, 1)[1].split(mutations.END, 1)[0].strip()
    assert table == mutations.table(record)
