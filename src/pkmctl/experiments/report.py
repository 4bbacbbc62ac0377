"""The reproduction report: ``report.md`` and a self-contained ``report.html``.

The report is assembled from the Markdown each experiment wrote (``table4.md``, ``table6.md``,
``observers.md``, ``stability.md``) and the deviations from the paper (``deviations.md``, the same
text as the README's section). The HTML embeds every figure as a data URI, so it is one file that
can be mailed. The Markdown → HTML conversion covers what the experiments write: headings,
paragraphs, bullet lists, tables, images (PNG figures, the GIF animation), ``**bold**`` and
```code```.
"""

from __future__ import annotations

import base64
import html
import re
from importlib import resources
from pathlib import Path

from pkmctl.experiments.runs import VOCABULARY

__all__ = ["IMAGE_TYPES", "deviations", "markdown", "to_html", "write"]


def deviations() -> str:
    """The deviations from the paper, as Markdown (shared with the README)."""
    return (resources.files("pkmctl.experiments") / "deviations.md").read_text(encoding="utf-8")


def _demote(md: str) -> str:
    return re.sub(r"^(#+) ", r"#\1 ", md, flags=re.M)


def markdown(folder: Path, meta: dict) -> str:
    """The report's Markdown from the section files present in ``folder``.

    Parameters
    ----------
    folder : Path
        The folder holding the sections (``NAME.md`` per experiment).
    meta : dict
        The run's metadata (``version``: pkmctl's).
    """
    parts = ["# Reproduction of Par2 control at very high accelerations with pkmctl\n",
             "Paper: *Nonlinear Control of Parallel Manipulators for Very High Accelerations Without "
             "Velocity Measurement: Stability Analysis and Experiments on Par2 Parallel Manipulator*. "
             "Every number below is computed by this run; the paper's values are from the real robot "
             f"and are printed beside ours. pkmctl {meta.get('version', '')}.\n", VOCABULARY]
    from pkmctl.experiments import EXPERIMENTS

    for name in EXPERIMENTS:
        path = folder / f"{name}.md"
        if path.exists():
            parts.append(_demote(path.read_text(encoding="utf-8")))
    parts.append("## Deviations from the paper\n\n" + deviations())
    return "\n".join(parts)


def _inline(text: str) -> str:
    text = html.escape(text)
    text = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", text)
    text = re.sub(r"\*(.+?)\*", r"<em>\1</em>", text)
    return re.sub(r"`(.+?)`", r"<code>\1</code>", text)


IMAGE_TYPES = {".png": "image/png", ".gif": "image/gif", ".svg": "image/svg+xml"}
"""Media types of the images the report embeds, by suffix (an animation is a GIF)."""


def _image(caption: str, src: str, folder: Path) -> str:
    data = base64.b64encode((folder / src).read_bytes()).decode("ascii")
    mime = IMAGE_TYPES.get(Path(src).suffix.lower(), "image/png")
    return (f'<figure><img alt="{html.escape(caption)}" src="data:{mime};base64,{data}">'
            f"<figcaption>{html.escape(caption)}</figcaption></figure>")


def to_html(md: str, folder: Path) -> str:
    """Convert the report's Markdown to one self-contained HTML page (figures embedded).

    Parameters
    ----------
    md : str
        The report's Markdown.
    folder : Path
        The folder of the figures it links.
    """
    out, para, lines = [], [], md.splitlines()

    def flush():
        if para:
            out.append(f"<p>{_inline(' '.join(para))}</p>")
            para.clear()

    i = 0
    while i < len(lines):
        line = lines[i].rstrip()
        if not line.strip():
            flush()
        elif m := re.match(r"^(#{1,6}) (.*)", line):
            flush()
            out.append(f"<h{len(m[1])}>{_inline(m[2])}</h{len(m[1])}>")
        elif m := re.match(r"^!\[(.*)\]\((.*)\)$", line.strip()):
            flush()
            out.append(_image(m[1], m[2], folder))
        elif line.startswith("|"):
            flush()
            rows = []
            while i < len(lines) and lines[i].startswith("|"):
                rows.append([c.strip() for c in lines[i].strip().strip("|").split("|")])
                i += 1
            head, body = rows[0], [r for r in rows[1:] if not all(set(c) <= set("-: ") for c in r)]
            out.append("<table><thead><tr>" + "".join(f"<th>{_inline(c)}</th>" for c in head)
                       + "</tr></thead><tbody>" + "".join(
                           "<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in r) + "</tr>" for r in body)
                       + "</tbody></table>")
            continue
        elif re.match(r"^\s*[-*] ", line):
            flush()
            items = []
            while i < len(lines) and (re.match(r"^\s*[-*] ", lines[i]) or
                                      (lines[i].startswith("  ") and items)):
                text = re.sub(r"^\s*[-*] ", "", lines[i])
                if re.match(r"^\s*[-*] ", lines[i]):
                    items.append(text.strip())
                else:
                    items[-1] += " " + text.strip()
                i += 1
            out.append("<ul>" + "".join(f"<li>{_inline(t)}</li>" for t in items) + "</ul>")
            continue
        else:
            para.append(line.strip())
        i += 1
    flush()
    style = ("body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;"
             "line-height:1.45;color:#222}table{border-collapse:collapse;margin:1em 0;font-size:.9em}"
             "th,td{border:1px solid #ccc;padding:.3em .6em;text-align:left}th{background:#f3f3f3}"
             "img{max-width:100%}figure{margin:1.5em 0}figcaption{color:#555;font-size:.9em}"
             "code{background:#f3f3f3;padding:0 .2em}")
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<title>pkmctl reproduction report</title>"
            f"<style>{style}</style></head><body>\n" + "\n".join(out) + "\n</body></html>\n")


def write(folder: Path) -> list[Path]:
    """Write ``report.md`` and ``report.html`` into ``folder`` from the sections it holds.

    Parameters
    ----------
    folder : Path
        The folder holding the sections; the report is written beside them.
    """
    from importlib.metadata import PackageNotFoundError, version

    try:
        meta = {"version": version("pkmctl")}
    except PackageNotFoundError:
        meta = {}
    md = markdown(folder, meta)
    (folder / "report.md").write_text(md, encoding="utf-8")
    (folder / "report.html").write_text(to_html(md, folder), encoding="utf-8")
    return [folder / "report.md", folder / "report.html"]
