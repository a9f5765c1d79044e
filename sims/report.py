"""A self-contained HTML report: figures, and tables of our numbers beside the sources' numbers.

Images are referenced by relative path (they sit under the same ``out/`` folder); a small script marks
how many of them the browser loaded, which the browser test reads back.
"""

from __future__ import annotations

import dataclasses
import html
import math
import os
import time
from pathlib import Path

from robust_dexterity.sims.common import write_text_atomic

# The element whose data-loaded/data-total attributes the report's script sets once every image
# has loaded or failed: a browser test reads it (tests/browser.py).
IMAGE_CHECK_ID = "rdex-image-check"


@dataclasses.dataclass
class Comparison:
    """One number of ours beside the source's, and a sentence for any discrepancy."""

    quantity: str
    ours: str
    source: str
    note: str = ""


@dataclasses.dataclass
class Table:
    columns: list[str]
    rows: list[list[str]]
    caption: str = ""


@dataclasses.dataclass
class Section:
    title: str
    text: str = ""
    figures: list[Path] = dataclasses.field(default_factory=list)
    tables: list[Table] = dataclasses.field(default_factory=list)
    comparisons: list[Comparison] = dataclasses.field(default_factory=list)
    links: list[tuple[str, Path]] = dataclasses.field(default_factory=list)


@dataclasses.dataclass
class StageContext:
    """What a study's report stage gets from ``rdex demo`` (the study's params come as arguments,
    so no section depends on the demo's configuration)."""

    out: Path  # the report's folder (--out); each study writes under out/<study>/
    quick: bool  # --quick: shortened runs (for tests)
    meshcat: object  # Meshcat used to record replays (always), live when --meshcat


def fmt(value, digits: int = 4) -> str:
    """A number for a report cell: ``digits`` significant digits, "-" for None, yes/no."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if value == 0.0:
            return "0"
        if not math.isfinite(value):
            return str(value)
        return f"{value:.{digits}g}"
    return str(value)


_STYLE = """
body { font-family: sans-serif; max-width: 1100px; margin: 2em auto; color: #222; }
table { border-collapse: collapse; margin: 1em 0; }
th, td { border: 1px solid #bbb; padding: 0.3em 0.6em; text-align: left; vertical-align: top; }
th { background: #eee; }
img { max-width: 100%; border: 1px solid #ddd; margin: 0.5em 0; }
figure { margin: 1em 0; }
.small { color: #666; font-size: 90%; }
"""

_IMAGE_CHECK_SCRIPT = f"""
<div id="{IMAGE_CHECK_ID}" data-loaded="-1" data-total="-1"></div>
<script>
window.addEventListener('load', function () {{
  var images = Array.from(document.images);
  var loaded = images.filter(function (im) {{ return im.complete && im.naturalWidth > 0; }});
  var mark = document.getElementById('{IMAGE_CHECK_ID}');
  mark.setAttribute('data-loaded', String(loaded.length));
  mark.setAttribute('data-total', String(images.length));
}});
</script>
"""


def _esc(value) -> str:
    return html.escape(str(value))


def _table_html(table: Table) -> str:
    head = "".join(f"<th>{_esc(c)}</th>" for c in table.columns)
    body = "".join(
        "<tr>" + "".join(f"<td>{_esc(cell)}</td>" for cell in row) + "</tr>" for row in table.rows
    )
    caption = f"<caption>{_esc(table.caption)}</caption>" if table.caption else ""
    return f"<table>{caption}<tr>{head}</tr>{body}</table>"


def _relative(path: Path, root: Path) -> str:
    return Path(os.path.relpath(Path(path).resolve(), root.resolve())).as_posix()


def write_report(path: Path, title: str, sections: list[Section], *, intro: str = "") -> Path:
    """Writes the report to ``path``; figure and link paths are made relative to its folder."""
    path = Path(path)
    root = path.parent
    root.mkdir(parents=True, exist_ok=True)
    parts = [
        "<!DOCTYPE html><html><head><meta charset='utf-8'>",
        f"<title>{_esc(title)}</title><style>{_STYLE}</style></head><body>",
        f"<h1>{_esc(title)}</h1>",
        f"<p class='small'>generated {time.strftime('%Y-%m-%d %H:%M:%S')}</p>",
    ]
    if intro:
        parts.append(f"<p>{_esc(intro)}</p>")
    parts.append("<ul>")
    parts += [f"<li><a href='#s{i}'>{_esc(s.title)}</a></li>" for i, s in enumerate(sections)]
    parts.append("</ul>")
    for i, section in enumerate(sections):
        parts.append(f"<h2 id='s{i}'>{_esc(section.title)}</h2>")
        if section.text:
            parts += [f"<p>{_esc(p)}</p>" for p in section.text.split("\n\n")]
        if section.comparisons:
            parts.append(
                _table_html(
                    Table(
                        ["quantity", "ours", "source", "discrepancy explained"],
                        [[c.quantity, c.ours, c.source, c.note] for c in section.comparisons],
                    )
                )
            )
        parts += [_table_html(t) for t in section.tables]
        for figure in section.figures:
            rel = _relative(figure, root)
            parts.append(
                f"<figure><img src='{_esc(rel)}' alt='{_esc(Path(figure).name)}'>"
                f"<figcaption class='small'>{_esc(rel)}</figcaption></figure>"
            )
        if section.links:
            parts.append("<ul>")
            parts += [
                f"<li><a href='{_esc(_relative(target, root))}'>{_esc(label)}</a></li>"
                for label, target in section.links
            ]
            parts.append("</ul>")
    parts.append(_IMAGE_CHECK_SCRIPT)
    parts.append("</body></html>")
    write_text_atomic(path, "\n".join(parts))
    return path
