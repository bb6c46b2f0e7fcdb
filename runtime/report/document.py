"""``report.md``: sections written by ``itogen reproduce``, each a title and Markdown body."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class Report:
    """An ordered list of Markdown sections written to ``out/report.md``."""

    title: str
    sections: list[tuple[str, str]] = field(default_factory=list)

    def add(self, heading: str, body: str, *, at: int | None = None) -> None:
        """Append a section, or insert it at index ``at``."""
        section = (heading, body.strip() + "\n")
        if at is None:
            self.sections.append(section)
        else:
            self.sections.insert(at, section)

    def markdown(self) -> str:
        parts = [f"# {self.title}\n"]
        parts += [f"## {heading}\n\n{body}" for heading, body in self.sections]
        return "\n".join(parts)

    def write(self, out_dir: str | Path) -> Path:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        path = out / "report.md"
        path.write_text(self.markdown())
        return path


def anchor(heading: str) -> str:
    """The GitHub-style link target of a Markdown heading: ``#chapter-4-observer-based…``."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return "#" + text.replace(" ", "-")


def check_table(checks) -> str:
    """A Markdown table of :class:`runtime.model.checks.Check` results."""
    rows = ["| check | passed | measured | required to pass | detail |", "|---|---|---|---|---|"]
    for c in checks:
        rows.append(f"| `{c.name}` | {'yes' if c.passed else '**NO**'} | {c.measured} | "
                    f"{c.required} | {c.detail} |")
    return "\n".join(rows)
