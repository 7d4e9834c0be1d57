"""Figures and Table 1 from a sweep's results folder, next to the paper's values.

    make_all(results_dir, paper_path) -> [written paths]
      RESULTS_DIR/figures/fig1_maintenance.png  (a) POMCP, (b) RAGE [, (c) PGS]: average
          discounted return vs simulations, one curve per worker expertise
      RESULTS_DIR/figures/fig3_assembly.png     RAGE vs POMCP (vs PGS) on Assembly
      RESULTS_DIR/table1.md                     Table 1: best return per planner/problem

Our values are solid lines with SE error bars; the paper's (paper_results.json) are dashed,
faded lines in the same colours with a faint SE band. Missing cells are simply not drawn.
"""
from __future__ import annotations

import json
import math
import os
from typing import Optional

from airec_jax.io import write_text_atomic

LEVELS = ("low", "medium", "high")
LEVEL_COLOURS = {"low": "tab:blue", "medium": "tab:orange", "high": "tab:green"}
LEVEL_MARKERS = {"low": "s", "medium": "o", "high": "*"}
PLANNER_ORDER = ("rage", "pomcp", "pgs")        # the paper's Assembly legend: RAGE, POMCP
PLANNER_LABELS = {"pomcp": "POMCP", "rage": "RAGE", "pgs": "PGS"}
PLANNER_COLOURS = {"rage": "tab:red", "pomcp": "tab:blue", "pgs": "tab:green"}
PLANNER_MARKERS = {"rage": "^", "pomcp": "s", "pgs": "D"}
PAPER_TABLE_SIMS = 131072
DODGE = 0.07          # octaves between our curves at the same budget


# ---- data -------------------------------------------------------------------------------
PACKAGED_PAPER_RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data",
                                      "paper_results.json")


def find_paper_results() -> Optional[str]:
    """../shared/paper/paper_results.json from the repo root, then from the cwd, then the
    copy shipped with the package (airec_jax/data/paper_results.json)."""
    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    for base in (repo, os.getcwd()):
        path = os.path.join(base, "..", "shared", "paper", "paper_results.json")
        if os.path.isfile(path):
            return os.path.normpath(path)
    return PACKAGED_PAPER_RESULTS if os.path.isfile(PACKAGED_PAPER_RESULTS) else None


def load_paper(path: Optional[str]) -> Optional[dict]:
    if not path:
        return None
    with open(path) as f:
        return json.load(f)


def load_results(results_dir: str) -> list:
    """Cell records (OUT/cells/*.json), or the rows of OUT/summary.csv if no cell files."""
    from airec_jax import sweep
    recs = sweep.collect(results_dir)
    if not recs:
        csv_path = os.path.join(results_dir, "summary.csv")
        if os.path.isfile(csv_path):
            recs = sweep.read_summary_csv(csv_path)
    return recs


def curves(records: list) -> dict:
    """{(domain, setting, planner): [(sims, mean, se), ...] sorted by sims}."""
    out = {}
    for r in records:
        try:
            pt = (int(r["sims"]), float(r["discounted_return_mean"]),
                  float(r["discounted_return_se"]))
        except (KeyError, TypeError, ValueError):
            continue
        if not math.isfinite(pt[1]):
            continue
        out.setdefault((r["domain"], r["setting"], r["planner"]), []).append(pt)
    return {k: sorted(v) for k, v in out.items()}


def paper_curve(paper: Optional[dict], domain: str, planner: str, level=None) -> list:
    if not paper:
        return []
    node = paper.get("figures", {}).get(domain, {}).get(planner)
    if level is not None and isinstance(node, dict):
        node = node.get(level)
    if not isinstance(node, list):
        return []
    return sorted((int(p["sims"]), float(p["mean"]), float(p["se"])) for p in node)


def _meta(records):
    eps = sorted({int(r["episodes"]) for r in records if "episodes" in r})
    seeds = sorted({int(r["seed"]) for r in records if "seed" in r})
    parts = []
    if eps:
        parts.append("episodes " + "/".join(map(str, eps)))
    if seeds:
        parts.append("seed " + "/".join(map(str, seeds)))
    return ", ".join(parts)


# ---- drawing ----------------------------------------------------------------------------
def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _sims_label(n: int) -> str:
    return f"{n // 1024}k" if n >= 1024 and n % 1024 == 0 else str(n)


def _setup_axis(ax, xs):
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullLocator
    ax.set_xscale("log", base=2)
    if xs:
        lo, hi = min(xs), max(xs)
        k0, k1 = int(math.floor(math.log2(lo))), int(math.ceil(math.log2(hi)))
        step = 1 if k1 - k0 <= 8 else 2
        ticks = [2 ** k for k in range(k0, k1 + 1, step)]
        ax.xaxis.set_major_locator(FixedLocator(ticks))
        ax.xaxis.set_minor_locator(NullLocator())
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: _sims_label(int(round(v)))))
        ax.set_xlim(lo / 2 ** 0.35, hi * 2 ** 0.35)
    ax.set_xlabel("Simulations per step")
    ax.grid(True, which="major", alpha=0.3)


def _draw_ours(ax, pts, colour, marker, label, dodge=0.0):
    """Our curve; ``dodge`` shifts it sideways by that many octaves so that the error
    bars of curves at the same budgets do not hide each other."""
    if not pts:
        return None
    xs, ys, es = zip(*pts)
    xs = [x * 2.0 ** dodge for x in xs]
    return ax.errorbar(xs, ys, yerr=es, color=colour, marker=marker, markersize=5,
                       linewidth=1.6, capsize=3, label=label, zorder=3)


def _draw_paper(ax, pts, colour, label=None):
    if not pts:
        return None
    xs, ys, es = zip(*pts)
    ax.fill_between(xs, [y - e for y, e in zip(ys, es)], [y + e for y, e in zip(ys, es)],
                    color=colour, alpha=0.10, linewidth=0, zorder=1)
    return ax.plot(xs, ys, color=colour, linestyle="--", linewidth=1.3, alpha=0.55,
                   label=label, zorder=2)[0]


def _style_handles(have_ours, have_paper):
    from matplotlib.lines import Line2D
    hs = []
    if have_ours:
        hs.append(Line2D([], [], color="0.2", linewidth=1.6, marker="o", markersize=4,
                         label="ours (mean \u00b1 SE)"))
    if have_paper:
        hs.append(Line2D([], [], color="0.2", linewidth=1.3, linestyle="--", alpha=0.55,
                         label="paper (\u00b1 SE band)"))
    return hs


def _no_data(ax, have_ours, drew_any=None):
    """Say so in the panel when we have no results for it (the paper's may be drawn)."""
    drew_any = have_ours if drew_any is None else drew_any
    if not drew_any:
        ax.text(0.5, 0.5, "no results", transform=ax.transAxes, ha="center",
                va="center", color="0.45", fontsize=10)
    elif not have_ours:
        ax.text(0.5, 0.04, "no results of ours yet (paper only)", transform=ax.transAxes,
                ha="center", va="bottom", color="0.45", fontsize=9)


def plot_maintenance(data: dict, paper: Optional[dict], path: str, meta: str = "") -> str:
    """Figure 1: (a) POMCP, (b) RAGE (and (c) PGS if we have it) on Maintenance."""
    from matplotlib.lines import Line2D
    plt = _plt()
    planners = ["pomcp", "rage"] + (["pgs"] if any(k[0] == "maintenance" and k[2] == "pgs"
                                                   for k in data) else [])
    fig, axes = plt.subplots(1, len(planners), figsize=(5.2 * len(planners), 4.6),
                             sharey=True, squeeze=False)
    axes = axes[0]
    have_ours = have_paper = False
    all_xs = [p[0] for k, v in data.items() if k[0] == "maintenance" for p in v]
    all_xs += [p[0] for pl in planners for lv in LEVELS
               for p in paper_curve(paper, "maintenance", pl, lv)]
    for i, (ax, planner) in enumerate(zip(axes, planners)):
        drew, drew_ours = False, False
        for level in LEVELS:
            ours = data.get(("maintenance", level, planner), [])
            ref = paper_curve(paper, "maintenance", planner, level)
            c = LEVEL_COLOURS[level]
            if _draw_paper(ax, ref, c):
                have_paper = drew = True
            if _draw_ours(ax, ours, c, LEVEL_MARKERS[level], level.capitalize(),
                          DODGE * (LEVELS.index(level) - 1)):
                have_ours = drew = drew_ours = True
        _setup_axis(ax, all_xs)
        ax.set_title(f"({'abc'[i]}) {PLANNER_LABELS[planner]}")
        _no_data(ax, drew_ours, drew)
        if i == 0:
            ax.set_ylabel("Avg. discounted return")
        ax.tick_params(labelleft=True)
    level_handles = [Line2D([], [], color=LEVEL_COLOURS[lv], marker=LEVEL_MARKERS[lv],
                            linewidth=1.6, label=lv.capitalize()) for lv in LEVELS]
    handles = level_handles + _style_handles(have_ours, have_paper)
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), frameon=False,
               bbox_to_anchor=(0.5, 0.0))
    title = "Maintenance: worker expertise low / medium / high"
    fig.suptitle(title + (f"  ({meta})" if meta else ""), fontsize=11)
    fig.tight_layout(rect=(0, 0.08, 1, 0.97))
    _save(fig, path)
    plt.close(fig)
    return path


def plot_assembly(data: dict, paper: Optional[dict], path: str, meta: str = "") -> str:
    """The Assembly figure: RAGE vs POMCP (vs PGS); one panel per Assembly setting run."""
    plt = _plt()
    settings = sorted({k[1] for k in data if k[0] == "assembly"},
                      key=lambda s: (s != "default", s)) or ["default"]
    fig, axes = plt.subplots(1, len(settings), figsize=(6.4 * len(settings), 5.0),
                             sharey=True, squeeze=False)
    axes = axes[0]
    have_ours = have_paper = False
    from matplotlib.lines import Line2D
    planners_seen = []
    for i, (ax, setting) in enumerate(zip(axes, settings)):
        xs, drew, drew_ours = [], False, False
        for planner in PLANNER_ORDER:
            ours = data.get(("assembly", setting, planner), [])
            ref = paper_curve(paper, "assembly", planner)
            c = PLANNER_COLOURS[planner]
            if _draw_paper(ax, ref, c):
                have_paper = drew = True
            if _draw_ours(ax, ours, c, PLANNER_MARKERS[planner], PLANNER_LABELS[planner],
                          DODGE * (PLANNER_ORDER.index(planner) - 1)):
                have_ours = drew = True
                drew_ours = True
            if (ours or ref) and planner not in planners_seen:
                planners_seen.append(planner)
            xs += [p[0] for p in ours + ref]
        _setup_axis(ax, xs)
        desc = {"default": "the model's 7-container layout",
                "paper": "the paper's 6-container layout"}.get(setting, setting)
        ax.set_title(f"setting {setting}: {desc}", fontsize=10)
        _no_data(ax, drew_ours, drew)
        if i == 0:
            ax.set_ylabel("Avg. discounted return")
        ax.tick_params(labelleft=True)
    handles = [Line2D([], [], color=PLANNER_COLOURS[p], marker=PLANNER_MARKERS[p],
                      linewidth=1.6, label=PLANNER_LABELS[p]) for p in planners_seen]
    handles += _style_handles(have_ours, have_paper)
    ncol = len(handles) if len(settings) > 1 else min(len(handles), 3)
    rows = -(-len(handles) // max(ncol, 1))
    if handles:
        fig.legend(handles=handles, loc="lower center", ncol=ncol, frameon=False,
                   bbox_to_anchor=(0.5, 0.0))
    fig.suptitle("Performance in Assembly" + (f"  ({meta})" if meta else ""), fontsize=11)
    fig.tight_layout(rect=(0, 0.035 + 0.055 * rows, 1, 0.97))
    _save(fig, path)
    plt.close(fig)
    return path


def _save(fig, path):
    """savefig into memory, then write atomically (no half-written PNG on a kill)."""
    import io
    from airec_jax.io import write_bytes_atomic
    buf = io.BytesIO()
    fig.savefig(buf, dpi=130, format="png")
    write_bytes_atomic(path, buf.getvalue())


# ---- Table 1 ----------------------------------------------------------------------------
def _fmt(mean, se, sims=None, paper=False):
    s = f"{mean:g} \u00b1 {se:g}" if paper else f"{mean:.2f} \u00b1 {se:.2f}"
    return s + (f" ({sims})" if sims is not None else "")


def table1(data: dict, paper: Optional[dict], meta: str = "") -> str:
    """Markdown Table 1: Problem | Planner | ours (best, largest budget) | paper."""
    paper_rows = {}
    for row in (paper or {}).get("table1_best", []):
        key = (row["problem"], row.get("setting"))
        paper_rows[key] = row
    problems = [("maintenance", lv, f"Maintenance, {lv.capitalize()}") for lv in LEVELS]
    asm = sorted({k[1] for k in data if k[0] == "assembly"},
                 key=lambda s: (s != "default", s)) or ["default"]
    for s in asm:
        problems.append(("assembly", s, "Assembly" if asm == ["default"]
                         else f"Assembly ({s})"))
    listed = {(d, s) for d, s, _ in problems}
    for d, s in sorted({(k[0], k[1]) for k in data} - listed):
        problems.append((d, s, f"{d.capitalize()}, {s}"))
    have_pgs = any(k[2] == "pgs" for k in data)
    planners = ["pomcp", "rage"] + (["pgs"] if have_pgs else [])

    lines = [
        "# Table 1: performance summary",
        "",
        "Average discounted return \u00b1 standard error. *Ours, best*: the budget with the "
        "highest mean among those run (its simulations per step in brackets; picking the "
        "maximum of noisy means flatters it slightly). *Ours, largest*: the largest budget "
        "run. *Paper*: its Table 1, whose values are the "
        f"{PAPER_TABLE_SIMS}-simulation points of its figures."
        + (f" Ours: {meta}." if meta else ""),
        "",
        "| Problem | Planner | Ours, best (sims) | Ours, largest (sims) | Paper "
        f"({PAPER_TABLE_SIMS} sims) |",
        "|---|---|---|---|---|",
    ]
    for domain, setting, label in problems:
        prow = paper_rows.get((domain, setting)) or (
            paper_rows.get((domain, None)) if domain == "assembly" else None)
        rows = []
        for planner in planners:
            pts = data.get((domain, setting, planner), [])
            ref = prow.get(planner) if prow else None
            if not pts and not ref:
                continue
            if pts:
                best = max(pts, key=lambda p: p[1])
                last = pts[-1]
                ours_best = _fmt(best[1], best[2], best[0])
                ours_last = _fmt(last[1], last[2], last[0])
            else:
                ours_best = ours_last = "\u2014"
            paper_val = _fmt(ref[0], ref[1], paper=True) if ref else "\u2014"
            rows.append((PLANNER_LABELS[planner], ours_best, ours_last, paper_val))
        for j, (pl, a, b, c) in enumerate(rows):
            lines.append(f"| {label if j == 0 else ''} | {pl} | {a} | {b} | {c} |")
    if not paper:
        lines += ["", "The paper's values were not available (no paper_results.json)."]
    lines.append("")
    return "\n".join(lines)


def make_all(results_dir: str, paper_path: Optional[str] = None) -> list:
    """Write the figures and Table 1 for ``results_dir``; returns the written paths."""
    records = load_results(results_dir)
    data = curves(records)
    paper = load_paper(paper_path)
    meta = _meta(records)
    fig_dir = os.path.join(results_dir, "figures")
    written = [
        plot_maintenance(data, paper, os.path.join(fig_dir, "fig1_maintenance.png"), meta),
        plot_assembly(data, paper, os.path.join(fig_dir, "fig3_assembly.png"), meta),
    ]
    table_path = os.path.join(results_dir, "table1.md")
    write_text_atomic(table_path, table1(data, paper, meta))
    written.append(table_path)
    return written
