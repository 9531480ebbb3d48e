"""``quadsweep report FILE``: one self-contained HTML page of a sweep result.

The page holds the sweep definition and the command that reproduces it, the
varied parameters ranked by how much they explain success, the success map
over the two top-ranked ones, the per-category tables with 95 % intervals and
feasibility, and the figures, embedded as base64 PNG so that the page can be
mailed or archived alone. How to read it: docs/results.md.
"""
from __future__ import annotations

import base64
import html
import json
import math
import os
import shutil
from pathlib import Path

import quadsmc.results.ranking as result_ranking
from quadsmc.errors import UserError

#: written into every page, so that quadsmc recognises its own before replacing one
REPORT_MARK = "quadsmc report"

_STYLE = """
body { font-family: system-ui, sans-serif; max-width: 70rem; margin: 2rem auto; padding: 0 1rem;
       color: #222; line-height: 1.4; }
table { border-collapse: collapse; margin: 0.5rem 0 1.5rem; font-size: 0.9rem; }
th, td { border: 1px solid #ccc; padding: 0.2rem 0.5rem; text-align: right; }
th { background: #f2f2f2; } td.l, th.l { text-align: left; }
pre { background: #f6f6f6; padding: 0.6rem; overflow-x: auto; font-size: 0.85rem; }
img { max-width: 100%; height: auto; border: 1px solid #ddd; margin: 0.3rem 0 1rem; }
.note { color: #555; font-size: 0.9rem; }
"""

#: after load, the page records how many of its images decoded (a headless
#: browser's dumped DOM then says whether the figures are visible)
_CHECK = ("window.addEventListener('load', function () { var im = document.images, k = 0;"
          " for (var i = 0; i < im.length; i++) { if (im[i].complete && im[i].naturalWidth > 0)"
          " k++; } document.body.setAttribute('data-images-decoded', k + '/' + im.length); });")


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        f = float(v)
        if math.isinf(f):
            return "inf" if f > 0 else "-inf"
        return repr(v) if isinstance(v, float) else str(v)
    if isinstance(v, str):
        if v in ("inf", "-inf"):          # result_files.dumps stores inf as this string
            return v
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise UserError(f"report: cannot write {type(v).__name__} into the sweep definition")


def sweep_toml(sweep: dict) -> str:
    """The stored sweep definition (``meta["sweep"]``) as a sweep file that
    ``quadsweep run`` reads back to the same samples."""
    lines = [f"name = {_toml_value(sweep['name'])}",
             f"description = {_toml_value(sweep.get('description', ''))}",
             f"n = {int(sweep['n'])}", f"seed = {int(sweep.get('seed', 0))}", "", "[base]"]
    lines += [f"{json.dumps(k)} = {_toml_value(v)}" for k, v in sweep.get("base", {}).items()]
    for entry in sweep.get("vary", []):
        lines += ["", f"[vary.{json.dumps(entry['name'])}]"]
        lines += [f"{k} = {_toml_value(v)}" for k, v in entry.items() if k != "name"]
    return "\n".join(lines) + "\n"


def _table(df, columns, heads=None, left=()) -> str:
    heads = heads or columns
    out = ["<table><tr>" + "".join(f"<th class='l'>{html.escape(h)}</th>" if c in left
                                    else f"<th>{html.escape(h)}</th>"
                                    for c, h in zip(columns, heads)) + "</tr>"]
    for row in df.to_dict(orient="records"):
        cells = []
        for c in columns:
            v = row[c]
            text = v if isinstance(v, str) else ("—" if v is None or (isinstance(v, float) and
                                                                      math.isnan(v))
                                                 else f"{v:.4g}" if isinstance(v, float) else str(v))
            cells.append(f"<td class='l'>{html.escape(text)}</td>" if c in left
                         else f"<td>{html.escape(text)}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    return "\n".join(out) + "</table>"


def _pct(rate, lo, hi) -> str:
    if rate is None or (isinstance(rate, float) and math.isnan(rate)):
        return "—"
    return f"{rate:.1%} [{100 * lo:.1f}, {100 * hi:.1f}]"


def _img(path: Path, alt: str) -> str:
    data = base64.b64encode(Path(path).read_bytes()).decode()
    return f"<img alt='{html.escape(alt)}' src='data:image/png;base64,{data}'>"


def check_report_target(p: Path) -> None:
    """Refuse to replace a file that is not a report quadsmc can prove it wrote."""
    from quadsmc.files.owned import file_problem
    if os.path.lexists(p):
        why = file_problem(p)
        if why is None:
            try:
                with open(p, "rb") as fh:
                    if REPORT_MARK.encode() not in fh.read(4096):
                        why = "is a quadsmc file but not a report"
            except OSError as exc:
                why = f"cannot be read ({exc.strerror})"
        if why:
            raise UserError(f"{p}: exists and {why}; quadsmc replaces only what it can prove "
                            "it wrote (move it away)")


def report_path(result: Path) -> Path:
    p = Path(result)
    return p.parent / f"{p.name.removesuffix('.parquet')}-report.html"


def report(result, out: Path | None = None, *, bins: int = 10, overwrite: bool = False) -> Path:
    """Write the HTML page of a result DataFrame (:func:`quadsmc.run`,
    :func:`quadsmc.sweep`) or result file and return its path: the sweep
    definition, the ranking of the varied parameters, the success map, the
    tables per category and the metric figures, embedded (docs/results.md §6).

    ``out``: an ``.html`` file (default for a file: beside it,
    ``<stem>-report.html``; a DataFrame needs one). An existing page is
    replaced only with ``overwrite`` and only if it is a report quadsmc
    wrote (the rule of every file quadsmc writes)."""
    import pandas as pd
    if isinstance(result, pd.DataFrame):
        if out is None:
            raise UserError("report: a DataFrame has no file to write the page beside; pass "
                            "out='PAGE.html'")
        return write_report(result, out=out, bins=bins, overwrite=overwrite)
    return write_report(Path(result), out=out, bins=bins, overwrite=overwrite)


def write_report(result, out: Path | None = None, bins: int = 10,
                 overwrite: bool = False) -> Path:
    """Write the HTML page of ``result`` (a result file, or a result
    DataFrame with ``out``) to ``out`` (default: beside the file,
    ``<stem>-report.html``), atomically; returns its path."""
    import contextlib

    import pandas as pd

    from quadsmc.limits import MAX_BINS, whole_number
    whole_number("--bins", bins, 2, MAX_BINS)
    is_frame = isinstance(result, pd.DataFrame)
    out = Path(out) if out is not None else report_path(result)
    if out.suffix.lower() not in (".html", ".htm"):
        raise UserError(f"--out {out}: a report is an .html file")
    if not is_frame and os.path.lexists(out) and os.path.lexists(result) \
            and os.path.samefile(out, result):
        raise UserError(f"--out {out}: is the result itself; name another file")
    check_report_target(out)
    if os.path.lexists(out) and not overwrite:
        raise UserError(f"--out {out}: exists; pass --overwrite to replace it")
    if not out.parent.is_dir():
        raise UserError(f"--out {out}: the directory {out.parent} does not exist")
    from quadsmc.files.owned import write_text_with_token
    from quadsmc.files.targets import OutputLock
    with (contextlib.nullcontext() if is_frame else OutputLock(result, option="report")), \
            OutputLock(out) as out_lock:
        check_report_target(out)          # again, under the lock
        page = _page(result, out, bins, out_lock)
        write_text_with_token(out, lambda token: page.replace("{token}", token, 1),
                              out_lock.register)
    return out


def _page(result, out: Path, bins: int, lock) -> str:
    """The report's HTML, with ``{token}`` where its write token goes."""
    import quadsmc.figures.plots as plots
    import quadsmc.results.summary as results
    from quadsmc.core import layout as L
    from quadsmc.files.targets import temp_dir
    from quadsmc.results.analysis import result_of
    df, meta, label = result_of(result, "report")
    results.require_columns(df.columns, label, results.SUMMARY_COLUMNS, "the report's rates "
                            "need success and diverged")
    varied = results.varied_columns(df, meta)
    ranking = result_ranking.rank_drivers(df, varied, bins=bins) if varied else None
    split = results.split_columns(df)
    rates, quants = results.summarize(df, metrics=[m for m in (f"rms_e_late_{c}" for c in L.CHANNELS)
                                                   if m in df.columns]
                                      + [m for m in ("max_thrust_weight",) if m in df.columns])
    sweep = meta.get("sweep") or {}
    name = sweep.get("name", "?")
    parts = [f"<h1>quadsmc sweep '{html.escape(str(name))}'</h1>",
             f"<p>{html.escape(label if label == 'the DataFrame' else Path(result).name)}: "
             f"{len(df)} samples"
             + ("" if meta.get("complete", True) else " (INCOMPLETE)")
             + f"; quadsmc {html.escape(str(meta.get('version', '?')))}, created "
             + f"{html.escape(str(meta.get('created', '?')))}. "
             + html.escape(str(sweep.get("description", ""))) + "</p>"]
    tmp = temp_dir(out, lock)
    try:
        base = Path(tmp) / "f"
        # --- reproduce
        if sweep:
            parts += ["<h2>Sweep definition and how to reproduce it</h2>",
                      "<p>Save this as <code>sweep.toml</code> and run "
                      "<code>quadsweep run sweep.toml --out again.parquet</code>; the same seed "
                      "gives the same samples.</p>",
                      f"<pre>{html.escape(sweep_toml(sweep))}</pre>"]
        # --- drivers
        parts.append("<h2>What explains success</h2>")
        if ranking is not None and len(ranking):
            parts.append(f"<p class='note'>Method: {html.escape(result_ranking.RANK_METHOD)}.</p>")
            parts.append(_table(ranking, ["parameter", "same_as", "kind", "groups",
                                          "mutual_information", "spread"],
                                ["parameter", "same as", "groups by", "groups",
                                 "mutual information [bit]", "spread of success rates"],
                                left=("parameter", "same_as", "kind")))
            parts.append(_img(plots.ranking_figure(ranking, Path(f"{base}-drivers"))[0],
                              "ranking of the varied parameters"))
            pair = result_ranking.boundary_pair(ranking)
            if pair:
                parts += [f"<h2>The failure boundary: {html.escape(pair[0])} × "
                          f"{html.escape(pair[1])}</h2>",
                          _img(plots.success_map(df, pair[0], pair[1], bins,
                                                 Path(f"{base}-map"),
                                                 note="the two parameters that explain "
                                                      "success best", meta=meta)[0],
                               "success map")]
            top = ranking["parameter"].iloc[0]
            ch = next((c for c in L.CHANNELS if f".{c}." in top), "roll")
            m = f"rms_e_late_{ch}"
            if m in df.columns:
                same = str(ranking["same_as"].iloc[0] or "")
                parts.append(_img(plots.metric_vs_param(df, top, m, bins,
                                                        Path(f"{base}-metric"),
                                                        tied=[t for t in same.split(", ") if t],
                                                        meta=meta)[0],
                                  f"{m} against {top}"))
        else:
            parts.append("<p>The file names no varied parameter with two values or more.</p>")
        # --- per-category tables
        parts.append("<h2>Success" + (f" per {html.escape(' × '.join(split))}" if split else "")
                     + "</h2>")
        r = rates.copy()
        r["success [95 % Wilson]"] = [_pct(a, b, c) for a, b, c in
                                      zip(r["success_rate"], r["success_ci_lo"], r["success_ci_hi"])]
        r["feasible success [95 %]"] = [_pct(a, b, c) for a, b, c in
                                        zip(r["feasible_success_rate"], r["feasible_success_ci_lo"],
                                            r["feasible_success_ci_hi"])]
        cols = split + ["n", "success [95 % Wilson]", "diverged_rate", "success_infeasible",
                        "feasible success [95 %]"]
        parts.append(_table(r, cols, split + ["n", "success [95 % Wilson]", "diverged",
                                              "success & infeasible", "feasible success [95 %]"],
                            left=tuple(split)))
        if rates["success_infeasible"].isna().all():
            parts.append("<p class='note'>Feasibility is not recorded in this file.</p>")
        parts.append("<p class='note'>Success: not diverged and every channel settled into its "
                     "band. Success &amp; infeasible: succeeded only with more thrust than "
                     "metric.thrust_weight_limit × m g.</p>")
        if len(quants):
            q = quants.copy()
            parts += ["<h3>Metric quantiles (finite values)</h3>",
                      _table(q, split + ["metric", "unit", "count", "p5", "p50", "p95", "max"],
                             left=tuple(split) + ("metric", "unit"))]
        hist = [m for m in quants["metric"].unique()] if len(quants) else []
        if hist:
            parts.append(_img(plots.histograms(df, hist, Path(f"{base}-hist"))[0],
                              "metric distributions"))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        lock.register(tmp, False)
    page = ("<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
            f"<meta name='generator' content='{REPORT_MARK}'>"
            "<meta name='quadsmc-written' content='{token}'>"
            f"<title>quadsmc report: {html.escape(str(name))}</title>"
            f"<style>{_STYLE}</style><script>{_CHECK}</script></head><body>\n"
            + "\n".join(parts) + "\n</body></html>\n")
    return page


