"""The report's HTML: small functions that return strings, one stylesheet inline, no script and nothing
loaded from outside (the folder opens offline from any file browser)."""
from __future__ import annotations

import html
from typing import Iterable, Sequence
from urllib.parse import quote

CSS = """
body { font: 14px/1.4 system-ui, sans-serif; margin: 0 1.5em 2em; color: #222; }
header.provenance { position: sticky; top: 0; background: #fff8e1; border-bottom: 2px solid #f0c36d;
  padding: .4em .8em; margin: 0 -1.5em 1em; z-index: 1; }
header.provenance h1 { font-size: 1.2em; margin: .2em 0; }
header.provenance .flags { margin: .1em 0; }
.flag { display: inline-block; background: #ffe0b2; border: 1px solid #e0a050; border-radius: 3px;
  padding: 0 .35em; margin: 0 .2em .1em 0; font-size: .9em; }
.noflag { color: #555; font-size: .9em; }
table { border-collapse: collapse; margin: .5em 0 1em; }
th, td { border: 1px solid #ccc; padding: .15em .5em; text-align: left; font-size: .92em; }
img { max-width: 100%; height: auto; }
.charts img { max-width: 48%; margin: 0 1% 1em 0; vertical-align: top; }
figure.mapview { max-width: 520px; margin: 0 0 1em; }
section.query { border-top: 1px solid #bbb; padding: .5em 0 1em; }
section.query h2 { font-size: 1.05em; margin: .2em 0; }
.status { padding: 0 .4em; border-radius: 3px; color: #fff; font-size: .85em; }
.failed .status { background: #c62828; } .wrong .status { background: #ef6c00; }
.right .status { background: #2e7d32; } .unknown .status { background: #607d8b; }
.facts { margin: .2em 0 .5em; color: #333; }
.figs { display: flex; flex-wrap: wrap; gap: .6em; }
.figs figure { margin: 0; flex: 1 1 30%; min-width: 220px; }
.retrieved { display: flex; flex-wrap: wrap; gap: .4em; margin-top: .6em; }
.retrieved figure { margin: 0; width: 150px; font-size: .78em; }
.retrieved img { border: 4px solid #9e9e9e; box-sizing: border-box; width: 150px; }
.retrieved .true img { border-color: #2e7d32; } .retrieved .false img { border-color: #c62828; }
figcaption { font-size: .85em; color: #444; }
.swatch { display: inline-block; width: .8em; height: .8em; border: 1px solid #333; vertical-align: -1px; }
"""


def esc(x) -> str:
    return html.escape(str(x), quote=True)


def src(path: str) -> str:
    """A relative URL of a file in the report (names may hold spaces, #, ?)."""
    return esc(quote(path))


def page(title: str, header: str, body: str) -> str:
    return (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{esc(title)}</title>"
            f"<meta name=\"viewport\" content=\"width=device-width\"><style>{CSS}</style></head>\n"
            f"<body>\n{header}\n{body}\n</body></html>\n")


def flags_line(label: str, flags: Sequence[str]) -> str:
    """One run's provenance flags (core.provenance.flags): every page shows them in its header."""
    if flags:
        items = "".join(f"<span class=\"flag\">{esc(f)}</span>" for f in flags)
    else:
        items = "<span class=\"noflag\">no flags: images, models with weights and the method as configured</span>"
    return f"<p class=\"flags\"><b>{esc(label)}</b> flags: {items}</p>"


def header(title: str, runs: Iterable[tuple[str, Sequence[str]]], note: str = "") -> str:
    lines = "".join(flags_line(name, flags) for name, flags in runs)
    extra = f"<p class=\"noflag\">{note}</p>" if note else ""
    return f"<header class=\"provenance\"><h1>{esc(title)}</h1>{lines}{extra}</header>"


def table(head: Sequence[str], rows: Iterable[Sequence[str]], raw: bool = False) -> str:
    """A table; cells are escaped unless raw (already HTML)."""
    cell = (lambda c: str(c)) if raw else esc
    out = ["<table><tr>" + "".join(f"<th>{esc(h)}</th>" for h in head) + "</tr>"]
    out += ["<tr>" + "".join(f"<td>{cell(c)}</td>" for c in r) + "</tr>" for r in rows]
    return "".join(out) + "</table>"


def img(path: str, alt: str, lazy: bool = True) -> str:
    attr = ' loading="lazy"' if lazy else ""
    return f"<img src=\"{src(path)}\" alt=\"{esc(alt)}\"{attr}>"


def swatch(rgb: tuple[int, int, int]) -> str:
    return f"<span class=\"swatch\" style=\"background: rgb{tuple(int(v) for v in rgb)}\"></span>"


def figure(path: str | None, alt: str, caption: str, css: str = "") -> str:
    """A figure with an image (or, path None, only its caption: what is missing and why); caption is HTML."""
    inner = img(path, alt) if path else ""
    cls = f" class=\"{css}\"" if css else ""
    return f"<figure{cls}>{inner}<figcaption>{caption}</figcaption></figure>"


def query_section(anchor: str, name: str, condition: str | None, status: str, status_text: str, facts: str,
                  figures: Sequence[str], retrieved: Sequence[str]) -> str:
    """One query: its status (failed | wrong | right | unknown), facts (HTML), pictures, retrieved images."""
    cond = f" <span class=\"noflag\">{esc(condition)}</span>" if condition else ""
    return (f"<section class=\"query {status}\" id=\"{esc(anchor)}\"><h2>{esc(name)}{cond} "
            f"<span class=\"status\">{esc(status_text)}</span></h2><p class=\"facts\">{facts}</p>"
            f"<div class=\"figs\">{''.join(figures)}</div><div class=\"retrieved\">{''.join(retrieved)}</div></section>")
