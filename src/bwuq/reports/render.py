"""The report's documents: one list of blocks rendered as a self-contained HTML file (figures
as base64 data URIs, inline CSS, no external references) and as Markdown (figures by
relative path), so both hold the same content.

Blocks: ("h1"|"h2"|"h3", text), ("p", text), ("warn", text), ("code", text),
("table", header, rows[, id]), ("figure", name, caption), ("details", summary, blocks).
"""

from __future__ import annotations

import base64
import html

__all__ = ["render_html", "render_md"]


CSS = ("body{font-family:Helvetica,Arial,sans-serif;max-width:1200px;margin:1em auto;padding:0 1em;"
       "color:#222;line-height:1.35}h1{font-size:1.45em;margin:0.3em 0}h2{font-size:1.2em;border-bottom:1px solid #ccc;"
       "margin-top:1.4em}table{border-collapse:collapse;margin:0.5em 0;font-size:0.82em}"
       "th,td{border:1px solid #ccc;padding:2px 6px;text-align:right}th{background:#f0f0f0}"
       "td:first-child,th:first-child{text-align:left}.warn{background:#fff3cd;border:2px solid #e0a800;"
       "padding:0.4em 0.8em;font-weight:bold;margin:0.4em 0}pre{background:#f6f6f6;padding:0.6em;"
       "overflow-x:auto;font-size:0.82em}figure{margin:1em 0}img{max-width:100%;height:auto}"
       "figcaption{font-size:0.85em;color:#555}details{margin:0.6em 0}summary{cursor:pointer;font-weight:bold}"
       "p{margin:0.4em 0}")


def _html_blocks(blocks, images, out) -> None:
    e = html.escape
    for blk in blocks:
        kind = blk[0]
        if kind in ("h1", "h2", "h3"):
            out.append(f"<{kind}>{e(blk[1])}</{kind}>")
        elif kind == "p":
            out.append(f"<p>{e(blk[1])}</p>")
        elif kind == "warn":
            out.append(f'<div class="warn">Warning: {e(blk[1])}</div>')
        elif kind == "code":
            out.append(f"<pre>{e(blk[1])}</pre>")
        elif kind == "table":
            head, rows = blk[1], blk[2]
            ident = f' id="{e(blk[3])}"' if len(blk) > 3 and blk[3] else ""
            out.append(f"<table{ident}>")
            out.append("<tr>" + "".join(f"<th>{e(str(h))}</th>" for h in head) + "</tr>")
            for row in rows:
                out.append("<tr>" + "".join(f"<td>{e(str(c))}</td>" for c in row) + "</tr>")
            out.append("</table>")
        elif kind == "figure":
            _, name, caption = blk
            b64 = base64.b64encode(images[name]).decode("ascii")
            out.append(f'<figure><img src="data:image/png;base64,{b64}" alt="{e(name)}">'
                       f"<figcaption>{e(name)}: {e(caption)}</figcaption></figure>")
        elif kind == "details":
            out.append(f"<details><summary>{e(blk[1])}</summary>")
            _html_blocks(blk[2], images, out)
            out.append("</details>")


def render_html(title, blocks, images) -> str:
    """The blocks as one self-contained HTML page (``images``: {name: PNG bytes})."""
    out = ["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
           '<meta name="generator" content="bwuq">',
           f"<title>{html.escape(title)}</title>", f"<style>{CSS}</style>", "</head>", "<body>"]
    _html_blocks(blocks, images, out)
    out += ["</body>", "</html>", ""]
    return "\n".join(out)


def _md_cell(c) -> str:
    return str(c).replace("|", "\\|").replace("\n", " ")


def _md_blocks(blocks, out, depth=0) -> None:
    for blk in blocks:
        kind = blk[0]
        if kind in ("h1", "h2", "h3"):
            out += ["#" * min(int(kind[1]) + depth, 6) + " " + blk[1], ""]
        elif kind == "p":
            out += [blk[1], ""]
        elif kind == "warn":
            out += [f"> **Warning:** {blk[1]}", ""]
        elif kind == "code":
            out += ["```", blk[1], "```", ""]
        elif kind == "table":
            head, rows = blk[1], blk[2]
            out.append("| " + " | ".join(_md_cell(h) for h in head) + " |")
            out.append("|" + "|".join("---" for _ in head) + "|")
            out += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in rows]
            out.append("")
        elif kind == "figure":
            _, name, caption = blk
            out += [f"![{name}](figures/{name})", "", f"*{name}: {caption}*", ""]
        elif kind == "details":
            out += [f"**{blk[1]}**", ""]
            _md_blocks(blk[2], out, depth)


def render_md(title, blocks) -> str:
    """The blocks as Markdown, figures by relative path (figures/NAME)."""
    out = ["<!-- written by bwuq report -->", ""]
    _md_blocks(blocks, out)
    return "\n".join(out)
