"""One self-contained HTML page beside a run's outputs: videos, images and tables.

The page links only to files in its own folder, by relative name, and carries its style inline,
so it opens from a file manager, an archive or a copied folder with no network. Every text that
comes from data is HTML-escaped. The demo, `gazelink bench latency` and the study's analysis
build their pages with this one template (gazelink.report_pages says what goes on each).
"""

from __future__ import annotations

import html
from dataclasses import dataclass, field
from pathlib import Path

PAGE_NAME = "index.html"

_STYLE = """
body { font: 15px/1.45 system-ui, sans-serif; margin: 1.5em auto; max-width: 1400px; padding: 0 1em;
       color: #1d1d1f; background: #fafafa; }
h1 { font-size: 1.5em; margin-bottom: 0.2em; }
h2 { font-size: 1.15em; margin-top: 1.6em; }
p.sub { color: #555; margin-top: 0; }
.videos { display: flex; flex-wrap: wrap; gap: 1em; }
figure { margin: 0; }
figcaption { color: #444; font-size: 0.9em; margin-top: 0.3em; }
video, img { max-width: 100%; background: #000; display: block; }
.videos video { width: 640px; }
table { border-collapse: collapse; margin: 0.5em 0; background: #fff; }
th, td { border: 1px solid #ccc; padding: 0.3em 0.7em; text-align: left; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
th { background: #eee; }
ul.files { columns: 3; font-size: 0.9em; }
"""


@dataclass(frozen=True)
class Video:
    """A video file in the page's folder (a WebM plays in every current browser)."""

    name: str
    caption: str


@dataclass(frozen=True)
class Image:
    """A PNG (or other browser image) in the page's folder."""

    name: str
    caption: str


@dataclass(frozen=True)
class Table:
    caption: str
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]


@dataclass(frozen=True)
class Page:
    title: str
    subtitle: str = ""
    videos: tuple[Video, ...] = ()
    tables: tuple[Table, ...] = ()
    images: tuple[Image, ...] = ()
    #: other files of the run worth a link (logs, JSON, CSV), by name in the page's folder
    files: tuple[str, ...] = ()
    notes: tuple[str, ...] = field(default=())


def _is_number(text: str) -> bool:
    try:
        float(text.replace(",", "").rstrip("%").split()[0])
    except (ValueError, IndexError):
        return False
    return True


def _local(name: str) -> str:
    """A relative link to a file beside the page: nothing that leaves the folder."""
    if "/" in name or "\\" in name or name.startswith(".") or ":" in name:
        raise ValueError(f"report: {name!r} is not a file name in the page's folder")
    return html.escape(name, quote=True)


def render(page: Page) -> str:
    """The page's HTML text."""
    e = html.escape
    parts = ["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
             '<meta name="viewport" content="width=device-width, initial-scale=1">',
             f"<title>{e(page.title)}</title>", f"<style>{_STYLE}</style>", "</head>", "<body>",
             f"<h1>{e(page.title)}</h1>"]
    if page.subtitle:
        parts.append(f'<p class="sub">{e(page.subtitle)}</p>')
    if page.videos:
        parts.append('<div class="videos">')
        for v in page.videos:
            # muted + playsinline: browsers let only muted videos play without a click
            parts.append(f'<figure><video src="{_local(v.name)}" controls muted loop playsinline preload="auto">'
                         f'</video><figcaption>{e(v.caption)} (<a href="{_local(v.name)}">{e(v.name)}</a>)'
                         "</figcaption></figure>")
        parts.append("</div>")
    for t in page.tables:
        parts.append(f"<h2>{e(t.caption)}</h2>")
        parts.append("<table><thead><tr>" + "".join(f"<th>{e(h)}</th>" for h in t.header) + "</tr></thead><tbody>")
        for row in t.rows:
            cells = "".join(f'<td class="num">{e(c)}</td>' if _is_number(c) else f"<td>{e(c)}</td>" for c in row)
            parts.append(f"<tr>{cells}</tr>")
        parts.append("</tbody></table>")
    for im in page.images:
        parts.append(f"<h2>{e(im.caption)}</h2>")
        parts.append(f'<figure><a href="{_local(im.name)}"><img src="{_local(im.name)}" alt="{e(im.caption)}">'
                     f"</a><figcaption>{e(im.name)}</figcaption></figure>")
    if page.notes:
        parts.append("<h2>Notes</h2><ul>" + "".join(f"<li>{e(n)}</li>" for n in page.notes) + "</ul>")
    if page.files:
        parts.append('<h2>All files</h2><ul class="files">'
                     + "".join(f'<li><a href="{_local(f)}">{e(f)}</a></li>' for f in page.files) + "</ul>")
    parts += ["</body>", "</html>", ""]
    return "\n".join(parts)


def write(folder: str | Path, page: Page) -> Path:
    """Write `page` as index.html into `folder` (beside the files it shows); its path."""
    folder = Path(folder)
    for name in [v.name for v in page.videos] + [i.name for i in page.images] + list(page.files):
        if not (folder / name).is_file():
            raise FileNotFoundError(f"report: {folder / name} is not there to show")
    path = folder / PAGE_NAME
    path.write_text(render(page), encoding="utf-8")
    return path
