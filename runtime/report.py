"""``report.md``: sections written by ``itogen reproduce``, each a title and Markdown body."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class Report:
    """An ordered list of Markdown sections written to ``out/report.md``."""

    title: str
    sections: list[tuple[str, str]] = field(default_factory=list)

    def add(self, heading: str, body: str) -> None:
        self.sections.append((heading, body.strip() + "\n"))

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


def check_table(checks) -> str:
    """A Markdown table of :class:`runtime.checks.Check` results."""
    rows = ["| check | passed | value | tolerance | detail |", "|---|---|---|---|---|"]
    for c in checks:
        rows.append(f"| `{c.name}` | {'yes' if c.passed else '**NO**'} | {c.value:.3g} | "
                    f"{c.tolerance:.0e} | {c.detail} |")
    return "\n".join(rows)
