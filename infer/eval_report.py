"""What `seamgpt eval` writes: results.csv / errors.csv, table.md (the paper's Table 1 layout:
one column per mesh, an average) and report.html (each cell opening that mesh's viewer on
that method). Pure functions of the result rows."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from seamgpt.infer.backend.metrics import TEXTURABLE
from seamgpt.infer.eval_methods import METHODS
from seamgpt.seam_extract.files import atomic_path, write_text_atomic


# the sections of table.md after the main table and the per-mesh one: (title, row field, format)
_SECTIONS = (
    ("Charts (UV islands of the atlas)", "charts", "{:.0f}"),
    ("Seam length (mesh units)", "seam_length", "{:.3g}"),
    ("Worst chart (mean distortion of the most distorted chart, at its own 3D area)", "worst_chart", "{:.3f}"),
    ("Angular distortion (mean |log s1/s2|; 0: conformal)", "angular", "{:.3f}"),
    ("Area distortion (mean |log s1 s2|; 0: area-preserving)", "area", "{:.3f}"),
    ("Packing efficiency (UV area over the atlas's bounding rectangle)", "packing", "{:.3f}"),
    ("Flipped faces (fraction with signed UV area <= 0; xatlas mirrors whole charts, which counts here)", "flipped_frac", "{:.4f}"),
    ("Folded faces (fraction turned over or collapsed inside their own chart; a chart mirrored as a whole is not folded)", "folded_frac", "{:.4f}"),
    ("Seam F1 against the mesh's own (artist) seams, edge by edge", "seam_f1", "{:.3f}"),
    ("Seconds", "seconds", "{:.2f}"),
)


def median_table(rows: list[dict]) -> str:
    """One row per method: the median over its meshes of each figure users compare by."""
    methods = [m for m in METHODS if any(r["method"] == m for r in rows)]
    cols = (("mean", "{:.3f}"), ("worst_chart", "{:.3f}"), ("angular", "{:.3f}"), ("area", "{:.3f}"), ("charts", "{:.0f}"),
            ("seam_length", "{:.3g}"), ("packing", "{:.3f}"), ("folded_frac", "{:.4f}"), ("seam_f1", "{:.3f}"), ("seconds", "{:.2f}"))
    lines = ["| method | meshes | " + " | ".join(c for c, _ in cols) + " |", "|---" * (len(cols) + 2) + "|"]
    for m in methods:
        got = [r for r in rows if r["method"] == m]
        cells = []
        for c, fmt in cols:
            vals = [float(r[c]) for r in got if r.get(c) not in (None, "")]
            cells.append(fmt.format(float(np.median(vals))) if vals else "-")
        lines.append(f"| {m} | {len(got)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def markdown_table(rows: list[dict], value: str = "mean", fmt: str = "{:.3f}", average: bool = True) -> str:
    meshes = list(dict.fromkeys(r["mesh"] for r in rows))
    methods = [m for m in METHODS if any(r["method"] == m for r in rows)]
    cell = {(r["mesh"], r["method"]): r[value] for r in rows}
    head = "| method | " + " | ".join(meshes) + (" | Average |" if average else " |")
    sep = "|---" * (len(meshes) + 1 + int(average)) + "|"
    lines = [head, sep]
    for m in methods:
        vals = [cell.get((mesh, m)) for mesh in meshes]
        cells = [fmt.format(float(v)) if v is not None else "-" for v in vals]
        if average:
            got = [float(v) for v in vals if v is not None]
            cells.append(fmt.format(np.mean(got)) if got else "-")
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def common_average(rows: list[dict], value: str = "mean") -> tuple[dict[str, float], int]:
    """Average per method over the meshes that every method in `rows` has (a fair comparison)."""
    methods = [m for m in METHODS if any(r["method"] == m for r in rows)]
    by_mesh: dict[str, dict[str, float]] = {}
    for r in rows:
        by_mesh.setdefault(r["mesh"], {})[r["method"]] = float(r[value])
    common = [m for m, d in by_mesh.items() if all(k in d for k in methods)]
    return {k: float(np.mean([by_mesh[m][k] for m in common])) for k in methods} if common else {}, len(common)


def rows_table(rows: list[dict]) -> str:
    """One row per mesh, one column per method: 'mean distortion (charts)'."""
    methods = [m for m in METHODS if any(r["method"] == m for r in rows)]
    meshes = list(dict.fromkeys(r["mesh"] for r in rows))
    cell = {(r["mesh"], r["method"]): r for r in rows}
    faces = {r["mesh"]: r["faces"] for r in rows}
    lines = ["| mesh | faces | " + " | ".join(methods) + " |", "|---" * (len(methods) + 2) + "|"]
    for mesh in meshes:
        cells = []
        for m in methods:
            r = cell.get((mesh, m))
            cells.append(f"{float(r['mean']):.3f} ({r['charts']})" if r else "-")
        lines.append(f"| {mesh} | {faces[mesh]} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_tables(out_dir: Path, rows: list[dict], bench: str) -> None:
    avg, n_common = common_average(rows)
    avg_charts, _ = common_average(rows, "charts")
    summary = [
        f"Average over the {n_common} meshes every method has (mean distortion / charts): "
        + ", ".join(f"{k} {v:.3f} / {avg_charts[k]:.0f}" for k, v in avg.items())
    ] if avg else []
    text = [
        f"# Distortion on {bench}",
        "",
        "Mean per-face distortion |log s1| + |log s2| after rescaling UV area to 3D area (lower is better).",
        "A method's Average is over the meshes it has; " + (summary[0] if summary else ""),
        "",
        markdown_table(rows, "mean"),
        "",
        "## Medians over meshes",
        "",
        median_table(rows),
        "",
        "## Per mesh: mean distortion (charts)",
        "",
        rows_table(rows),
        "",
    ]
    for title, value, fmt in _SECTIONS:
        text += [f"## {title}", "", markdown_table(rows, value, fmt), ""]
    write_text_atomic(out_dir / "table.md", "\n".join(text))


def slug(name: str) -> str:
    """A file name for a mesh name ('common3d/spot.obj' -> 'common3d_spot.obj')."""
    import re

    return re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._") or "mesh"


def unique_slug(name: str, taken: dict[str, str]) -> str:
    """slug(name), unless a different name of `taken` ({name: 'viewers/<slug>.html'}) already
    has it ('a b.obj' and 'a_b.obj'): then with a short hash of the name after it."""
    import hashlib

    s = slug(name)
    used = {Path(rel).name[: -len(".html")] for n, rel in taken.items() if n != name}
    return s if s not in used else f"{s}-{hashlib.sha256(name.encode()).hexdigest()[:8]}"


def write_report_html(path: Path, rows: list[dict], errors: list[dict], viewers: dict[str, str], bench: str) -> None:
    """The table of table.md as one page: a row per method, a column per mesh, each cell the mean
    distortion linking to that mesh's viewer with that method selected."""
    from html import escape

    meshes = list(dict.fromkeys(r["mesh"] for r in rows))
    methods = [m for m in METHODS if any(r["method"] == m for r in rows)]
    cell = {(r["mesh"], r["method"]): r for r in rows}
    order = {mesh: [m for m in METHODS if (mesh, m) in cell] for mesh in meshes}  # the viewer's buttons
    avg, n_common = common_average(rows)

    def link(mesh, text, method=None):
        if mesh not in viewers:
            return escape(text)
        frag = f"#source={order[mesh].index(method)}" if method else ""
        return f'<a href="{escape(viewers[mesh])}{frag}">{escape(text)}</a>'

    head = "".join(f"<th>{link(m, m)}<br><small>{cell[(m, order[m][0])]['faces']} faces</small></th>" for m in meshes)
    body = []
    for meth in methods:
        tds = []
        for mesh in meshes:
            r = cell.get((mesh, meth))
            over = r is not None and float(r["mean"]) > TEXTURABLE
            cls = ' class="over"' if over else ""
            tds.append("<td>-</td>" if r is None else
                       f'<td{cls} title="median {r["median"]:.3f}, p95 {r["p95"]:.3f}, '
                       f'worst chart {float(r.get("worst_chart", np.nan)):.3f}, angular {float(r.get("angular", np.nan)):.3f}, '
                       f'area {float(r.get("area", np.nan)):.3f}, packing {float(r.get("packing", np.nan)):.3f}, '
                       f'flipped {r["flipped_frac"]:.4f}, folded {float(r.get("folded_frac", 0)):.4f}, '
                       f'{r["charts"]} charts, {r["seconds"]:.2f} s">{link(mesh, "%.3f" % float(r["mean"]), meth)}'
                       f'{" &#9888;" if over else ""}<br><small>{r["charts"]} charts &middot; worst '
                       f'{float(r.get("worst_chart", np.nan)):.2f}</small></td>')
        got = [float(cell[(mesh, meth)]["mean"]) for mesh in meshes if (mesh, meth) in cell]
        tds.append(f"<td><b>{np.mean(got):.3f}</b></td>" if got else "<td>-</td>")
        body.append(f"<tr><th>{escape(meth)}</th>{''.join(tds)}</tr>")
    common = (f"<p>Average over the {n_common} meshes every method has: "
              + ", ".join(f"{escape(k)} <b>{v:.3f}</b>" for k, v in avg.items()) + "</p>") if avg else ""
    errs = "".join(f"<li>{escape(e['mesh'])}: {escape(e['method'])}: {escape(e['error'])}</li>" for e in errors)
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>seamgpt eval: {escape(bench)}</title>
<style>body{{font:13px/1.4 system-ui,sans-serif;margin:16px}} table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:3px 6px;text-align:right}} th{{background:#f4f4f4}} small{{color:#666}}
td.over{{background:#fde2dc}}</style>
</head><body>
<h1>Distortion on {escape(bench)}</h1>
<p>Mean per-face distortion |log s1| + |log s2| after rescaling the UV area to the 3D area (0 is isometric;
lower is better). Each cell opens that mesh's viewer on that method (checker, distortion colouring, seams,
UV layout); hover a cell for median, p95, the worst chart, angular and area distortion, packing
efficiency, flipped and folded fractions and seconds. A method's Average is over the meshes it has.
Cells marked &#9888; (shaded) are over {TEXTURABLE}: texels stretched by more than e^{TEXTURABLE} = 1.65x in
area or aspect, not an atlas to texture with. <b>flipped</b> counts faces with a non-positive UV area
(xatlas mirrors whole charts, which counts there); <b>folded</b> counts faces turned over inside their
own chart.</p>
<h2>Medians over meshes</h2>
{_html_table(median_table(rows))}
{common}
<table><tr><th>method</th>{head}<th>Average</th></tr>
{chr(10).join(body)}
</table>
{"<h2>Errors</h2><ul>" + errs + "</ul>" if errs else ""}
</body></html>
"""
    write_text_atomic(path, page)


def _html_table(md: str) -> str:
    """A markdown table of `median_table` as HTML."""
    from html import escape

    lines = [ln for ln in md.splitlines() if ln.strip() and not ln.startswith("|---")]
    cells = [[escape(c.strip()) for c in ln.strip("|").split("|")] for ln in lines]
    head = "".join(f"<th>{c}</th>" for c in cells[0])
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>" for row in cells[1:])
    return f"<table><tr>{head}</tr>{body}</table>"


def write_csv(path: Path, columns, rows) -> None:
    with atomic_path(path) as tmp, tmp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(columns))
        w.writeheader()
        w.writerows(rows)
