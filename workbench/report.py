"""A small, generic report: sections of markdown text, tables and PNG figures.

Presentation layer (with :mod:`workbench.plots` and :mod:`workbench.sections`). Every step
of the pipeline adds its own section; :meth:`Report.write` renders the report as
``index.md`` and ``index.html`` (plus one PNG per figure) in an output directory, each file
written atomically. The report knows nothing about the numbers it shows.

Layout: the title, a header (``Report.header``: e.g. date, version, seed, command), the
summary (:meth:`Report.set_summary`, with links to every section), then the sections.
Figures are numbered through the report ("Figure 3: ..."); a PNG that already lies in the
output directory is referenced where it is, not copied. Links and image sources are relative
to the output directory.

Examples
--------
>>> import tempfile, pathlib
>>> rep = Report("Demo")
>>> sec = rep.add_section("Experiment", "Six experiments of *seven* periods.",
...                 table={"quantity": ["lines", "noise"], "value": [1500, "1 %"]})
>>> out = pathlib.Path(tempfile.mkdtemp())
>>> sorted(p.name for p in rep.write(out).parent.iterdir())
['index.html', 'index.md']
"""

from __future__ import annotations

import html
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from markdown_it import MarkdownIt

from .errors import ConfigError
from .io import atomic_write, atomic_write_text
from .plots import save_figure

__all__ = ["Report", "Section"]

Table = Mapping[str, Sequence[Any]] | Sequence[Sequence[Any]]


@dataclass
class Section:
    """One report section: a title, markdown text, an optional table and figures."""

    title: str
    text: str = ""
    header: list[str] = field(default_factory=list)
    rows: list[list[str]] = field(default_factory=list)
    figures: list[Any] = field(default_factory=list)   # matplotlib figures or PNG paths
    captions: list[str] = field(default_factory=list)


def _cell(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _table(table: Table | None) -> tuple[list[str], list[list[str]]]:
    if table is None:
        return [], []
    if isinstance(table, Mapping):
        header = [str(k) for k in table]
        cols = [list(v) for v in table.values()]
        n = {len(c) for c in cols}
        if len(n) > 1:
            raise ConfigError(f"table: expected columns of equal length, got lengths {sorted(n)}")
        rows = [[_cell(c[i]) for c in cols] for i in range(n.pop() if n else 0)]
        return header, rows
    rows = [list(r) for r in table]
    if not rows:
        return [], []
    header, body = [str(h) for h in rows[0]], rows[1:]
    if any(len(r) != len(header) for r in body):
        raise ConfigError(f"table: expected rows of {len(header)} cells (as the header), got {[len(r) for r in body]}")
    return header, [[_cell(c) for c in r] for r in body]


def _slug(text: str) -> str:
    s = re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")
    return s or "section"


# CommonMark with raw HTML off: anything that looks like a tag in the text is escaped.
_MARKDOWN = MarkdownIt("commonmark", {"html": False})


def _inline(text: str) -> str:
    """One line of Markdown (code, bold, italic, links) as HTML, without a paragraph."""
    return _MARKDOWN.renderInline(str(text))


def _markdown_to_html(text: str) -> str:
    """A section's Markdown text as HTML (markdown-it-py, CommonMark)."""
    return _MARKDOWN.render(text.strip()).strip()


class Report:
    """An ordered collection of sections rendered to markdown and HTML.

    Parameters
    ----------
    title : str
        Report title (first heading).
    """

    def __init__(self, title: str, header: Mapping[str, Any] | None = None) -> None:
        self.title = str(title)
        self.sections: list[Section] = []
        self.header: dict[str, str] = {str(k): str(v) for k, v in (header or {}).items()}
        self.summary: Section | None = None

    def set_summary(self, text: str = "", table: Table | None = None) -> Section:
        """The summary shown right after the header (before the sections), with links to every section.

        Examples
        --------
        >>> rep = Report("r")
        >>> _ = rep.add_section("Fit", "done")
        >>> _ = rep.set_summary("All targets met.")
        >>> "[Fit](#fit)" in rep.to_markdown()
        True
        """
        header, rows = _table(table)
        self.summary = Section("Summary", str(text), header, rows)
        return self.summary

    def _slugs(self) -> list[str]:
        """One unique anchor per section (repeated titles get -2, -3, ...)."""
        out, seen = [], {"summary": 1}
        for sec in self.sections:
            base = _slug(sec.title)
            seen[base] = seen.get(base, 0) + 1
            out.append(base if seen[base] == 1 else f"{base}-{seen[base]}")
        return out

    def add_section(self, title: str, text: str = "", table: Table | None = None,
                    figures: Sequence[Any] = (), captions: Sequence[str] = ()) -> Section:
        """Append a section.

        Parameters
        ----------
        title : str
        text : str
            Markdown (paragraphs, ``-`` lists, inline code, bold, italic).
        table : mapping of column -> values, or sequence of rows (first row the header)
        figures : sequence of matplotlib figures or paths to PNG files
        captions : sequence of str, optional
            One caption per figure.
        """
        header, rows = _table(table)
        figures = list(figures)
        captions = [str(c) for c in captions]
        if captions and len(captions) != len(figures):
            raise ConfigError(f"captions: expected {len(figures)} captions (one per figure), got {len(captions)}")
        for i, f in enumerate(figures):
            if not (hasattr(f, "savefig") or isinstance(f, (str, Path))):
                raise ConfigError(f"figures[{i}]: expected a matplotlib figure or a PNG path, got {type(f).__name__}")
        sec = Section(str(title), str(text), header, rows, figures, captions)
        self.sections.append(sec)
        return sec

    def _figure_files(self, out: Path) -> list[list[str]]:
        names, used = [], set()
        for si, sec in enumerate(self.sections):
            sec_names = []
            for fi, fig in enumerate(sec.figures):
                if not hasattr(fig, "savefig"):
                    src = Path(fig)
                    if not src.is_file():
                        raise ConfigError(f"figures: expected an existing PNG file, got {str(src)!r}")
                    if src.resolve().parent == out.resolve():   # already there: no copy
                        used.add(src.name)
                        sec_names.append(src.name)
                        continue
                name = f"fig{si + 1:02d}-{fi + 1}-{_slug(sec.title)}.png"
                while name in used:
                    name = "x" + name
                used.add(name)
                path = out / name
                if hasattr(fig, "savefig"):
                    save_figure(fig, path)
                else:
                    atomic_write(path, lambda fh, src=src: fh.write(src.read_bytes()))
                sec_names.append(name)
            names.append(sec_names)
        return names

    def _captions(self) -> list[list[str]]:
        """Every figure's caption, numbered through the report."""
        out, k = [], 0
        for sec in self.sections:
            caps = []
            for fi in range(len(sec.figures)):
                k += 1
                caps.append(f"Figure {k}: {sec.captions[fi] if sec.captions else sec.title}")
            out.append(caps)
        return out

    def to_markdown(self, figure_names: list[list[str]] | None = None) -> str:
        """The report as markdown (figure names as written by :meth:`write`)."""
        out = [f"# {self.title}", ""]
        if self.header:
            out += [" · ".join(f"**{k}**: {v}" for k, v in self.header.items()), ""]
        slugs, caps = self._slugs(), self._captions()
        if self.summary is not None:
            out += ["## Summary", ""]
            out += self._md_body(self.summary)
            out += ["Sections: " + " · ".join(f"[{sec.title}](#{sl})" for sec, sl in zip(self.sections, slugs)), ""]
        for si, sec in enumerate(self.sections):
            out += [f'<a id="{slugs[si]}"></a>', "", f"## {sec.title}", ""]
            out += self._md_body(sec)
            for fi, name in enumerate((figure_names or [[]] * len(self.sections))[si]):
                alt = sec.captions[fi] if sec.captions else sec.title
                out += [f"![{alt}]({name})", "", f"*{caps[si][fi]}*", ""]
        return "\n".join(out)

    @staticmethod
    def _md_body(sec: Section) -> list[str]:
        out = []
        if sec.text.strip():
            out += [sec.text.strip(), ""]
        if sec.header:
            out.append("| " + " | ".join(sec.header) + " |")
            out.append("|" + "|".join("---" for _ in sec.header) + "|")
            out += ["| " + " | ".join(c.replace("|", "\\|") for c in r) + " |" for r in sec.rows]
            out.append("")
        return out

    @staticmethod
    def _html_body(sec: Section) -> list[str]:
        esc = html.escape
        body = []
        if sec.text.strip():
            body.append(_markdown_to_html(sec.text))
        if sec.header:
            head = "".join(f"<th>{esc(h)}</th>" for h in sec.header)
            rows = "".join("<tr>" + "".join(f"<td>{esc(c)}</td>" for c in r) + "</tr>" for r in sec.rows)
            body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
        return body

    def to_html(self, figure_names: list[list[str]] | None = None) -> str:
        """The report as a standalone HTML page."""
        esc = html.escape
        body = [f"<h1>{esc(self.title)}</h1>"]
        if self.header:
            body.append('<p class="meta">' + " &middot; ".join(
                f"<b>{esc(k)}</b>: {_inline(v)}" for k, v in self.header.items()) + "</p>")
        slugs, caps = self._slugs(), self._captions()
        if self.summary is not None:
            body.append('<section id="summary"><h2>Summary</h2>')
            body += self._html_body(self.summary)
            body.append('<p class="toc">Sections: ' + " &middot; ".join(
                f'<a href="#{sl}">{esc(sec.title)}</a>' for sec, sl in zip(self.sections, slugs)) + "</p></section>")
        for si, sec in enumerate(self.sections):
            body.append(f'<h2 id="{slugs[si]}">{esc(sec.title)}</h2>')
            body += self._html_body(sec)
            for fi, name in enumerate((figure_names or [[]] * len(self.sections))[si]):
                cap = caps[si][fi]
                body.append(f'<figure><img src="{esc(name)}" alt="{esc(cap)}">'
                            f'<figcaption>{esc(cap)}</figcaption></figure>')
        style = ("body{font-family:sans-serif;max-width:1200px;margin:1.5em auto;padding:0 1em;line-height:1.4}"
                 "h1{margin-bottom:0.2em}.meta{color:#444;font-size:0.9em;margin-top:0}"
                 "#summary{background:#f6f8fa;border:1px solid #d0d7de;padding:0.2em 1em 0.5em}"
                 "#summary h2{margin-top:0.5em}.toc{font-size:0.9em}"
                 "table{border-collapse:collapse;margin:0.5em 0}"
                 "td,th{border:1px solid #bbb;padding:2px 8px;text-align:right}"
                 "th{background:#eee}img{max-width:100%}figcaption{font-size:0.9em;color:#333}"
                 "code{background:#f2f2f2}")
        return ("<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\">"
                f"<title>{esc(self.title)}</title><style>{style}</style></head>\n<body>\n"
                + "\n".join(body) + "\n</body></html>\n")

    def write(self, out_dir) -> Path:
        """Write ``index.md``, ``index.html`` and the figures to ``out_dir``; returns ``index.html``."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        names = self._figure_files(out)
        atomic_write_text(out / "index.md", self.to_markdown(names))
        return atomic_write_text(out / "index.html", self.to_html(names))
