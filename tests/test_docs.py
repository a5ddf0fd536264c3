"""docs/scenario.md documents every key of the schema and is current."""

from __future__ import annotations

from pathlib import Path

from dualarm.task.schema_doc import markdown, rows

DOC = Path(__file__).resolve().parents[1] / "docs" / "scenario.md"


def test_every_key_is_described():
    keys = rows()  # raises KeyError for a key without a description
    assert len(keys) > 80
    assert all(desc for *_, desc in keys)


def test_docs_scenario_md_is_current():
    assert DOC.read_text(encoding="utf-8") == markdown(), (
        "docs/scenario.md is stale: run `python -m dualarm.task.schema_doc > docs/scenario.md`"
    )


def test_readme_opens_with_the_two_commands():
    readme = (DOC.parents[1] / "README.md").read_text(encoding="utf-8")
    head = readme[:400]
    assert "make demo" in head and "make test" in head
