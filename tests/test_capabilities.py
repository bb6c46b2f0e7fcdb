"""The capability table: every row's parser, runner, checks and report sections exist where the
convention says, and the command line, ``itogen check`` and ``itogen reproduce`` are what the
table lists, in its order."""

from __future__ import annotations

import pytest

from itogen.runtime.capabilities import (
    CAPABILITIES,
    capability_names,
    check_groups,
    report_sections,
    resolve,
)
from tests.helpers import run_itogen
from tests.import_graph import ROOT


@pytest.mark.parametrize("row", CAPABILITIES, ids=lambda c: c.subcommand)
def test_every_reference_of_a_row_resolves_in_its_folder(row):
    refs = [row.parser, row.runner, *([row.checks] if row.checks else []),
            *(ref for _, ref in row.report)]
    for ref in refs:
        assert callable(resolve(ref)), ref
        assert ref.startswith(f"itogen.runtime.{row.name}."), f"{ref} is outside {row.name}/"
    assert (ROOT / "runtime" / row.name / "command.py").is_file()


def test_subcommands_and_labels_are_unique():
    subcommands = [c.subcommand for c in CAPABILITIES]
    labels = [label for c in CAPABILITIES for label, _ in c.report]
    assert len(set(subcommands)) == len(subcommands) and len(set(labels)) == len(labels)


def test_help_lists_the_table_in_its_order(tmp_path):
    proc = run_itogen("--help", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    listed = [line.split()[0] for line in proc.stdout.split("COMMAND\n", 1)[1].splitlines()
              if line.startswith("    ") and not line.startswith("     ")]
    assert listed == [c.subcommand for c in CAPABILITIES]


def test_check_runs_each_rows_checks_in_the_table_order():
    groups = check_groups()
    assert list(groups) == [c.subcommand for c in CAPABILITIES if c.checks]
    assert all(groups.values())


def test_reproduce_runs_every_rows_sections_between_the_checks_and_the_summary():
    from itogen.runtime.report.reproduce import steps

    labels = [label for label, _ in steps()]
    assert labels[0] == "checks" and labels[-3:] == ["figures", "inventory", "summary"]
    assert labels[1:-3] == [label for label, _ in report_sections()]


def test_the_folders_are_the_capabilities():
    assert set(capability_names()) <= {p.name for p in (ROOT / "runtime").iterdir()}


def test_an_unknown_option_points_to_the_subcommands_help_and_the_nearest_option(tmp_path):
    proc = run_itogen("force", "--urdf", "double_pendulum", "--data", "r.csv", "--sigma-z", "1",
                      cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.strip() == ("itogen force: error: unrecognized arguments: --sigma-z 1; "
                                   "did you mean --sigma-q? (see `itogen force --help`)")
