"""The inventory of thesis results: well-formed rows, and a row for every table and figure
caption of chapters 3–6 (read from the thesis text when it is present)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from itogen.runtime.report.thesis_results import KINDS, THESIS_RESULTS

THESIS_DIR = Path(__file__).resolve().parents[3] / "shared" / "thesis"
CAPTION = re.compile(r"^(Figure|Table) (\d+)\.(\d+):", re.MULTILINE)
KEY = re.compile(r"^(table|fig|eq|claim)-([3-6])\.\d+(\.\d+)?(-[a-z0-9.-]+)?$")


def _thesis_text() -> str:
    files = sorted(THESIS_DIR.glob("*.txt")) if THESIS_DIR.is_dir() else []
    if not files:
        pytest.skip(f"thesis text not found in {THESIS_DIR} (not shipped with the repository)")
    return files[0].read_text(encoding="utf-8")


def _caption_keys(text: str) -> set[str]:
    """Keys of every 'Figure x.y:' / 'Table x.y:' caption line with x in 3…6."""
    prefix = {"Figure": "fig", "Table": "table"}
    return {f"{prefix[kind]}-{ch}.{num}" for kind, ch, num in CAPTION.findall(text)
            if 3 <= int(ch) <= 6}


def test_keys_are_unique():
    keys = [r.key for r in THESIS_RESULTS]
    assert len(keys) == len(set(keys)), sorted(k for k in keys if keys.count(k) > 1)


@pytest.mark.parametrize("row", THESIS_RESULTS, ids=lambda r: r.key)
def test_row_is_well_formed(row):
    assert KEY.match(row.key), row.key
    assert row.kind in KINDS
    assert row.chapter in (3, 4, 5, 6)
    assert int(row.key.split("-", 1)[1].split(".")[0]) == row.chapter
    assert row.kind == {"table": "table", "fig": "figure"}.get(row.key.split("-")[0], "claim")
    assert 0 < len(row.states) <= 200, len(row.states)
    assert row.location.strip()


@pytest.mark.parametrize("row", [r for r in THESIS_RESULTS if r.kind != "claim"],
                         ids=lambda r: r.key)
def test_table_and_figure_locations_name_their_number(row):
    number = row.key.split("-", 1)[1]
    assert row.location.startswith(("Table " if row.kind == "table" else "Fig. ") + number)


def test_every_caption_of_chapters_3_to_6_has_a_row():
    captions = _caption_keys(_thesis_text())
    assert len(captions) >= 37          # 33 figures and 4 tables; fewer means a parse failure
    missing = captions - {r.key for r in THESIS_RESULTS}
    assert not missing, f"thesis captions without a row: {sorted(missing)}"


def test_every_table_and_figure_row_is_a_caption():
    captions = _caption_keys(_thesis_text())
    extra = {r.key for r in THESIS_RESULTS if r.kind != "claim"} - captions
    assert not extra, f"rows for tables/figures the thesis does not caption: {sorted(extra)}"


def test_caption_parser_sees_a_missing_row():
    """The completeness test can fail: a caption with no row is reported."""
    text = "Figure 5.9: A figure no row lists\nTable 3.7: Neither\nFigure 7.1: Chapter 7\n"
    missing = _caption_keys(text) - {r.key for r in THESIS_RESULTS}
    assert missing == {"fig-5.9", "table-3.7"}
