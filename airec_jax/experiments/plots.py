"""Figures and Table 1 from a sweep's results folder, next to the paper's values.

    make_all(results_dir, paper_path) -> [written paths]
      RESULTS_DIR/figures/fig1_maintenance.png  (a) POMCP, (b) RAGE [, (c) PGS]: average
          discounted return vs simulations, one curve per worker expertise
      RESULTS_DIR/figures/fig3_assembly.png     RAGE vs POMCP (vs PGS) on Assembly
      RESULTS_DIR/figures/hotel_ecmr.png        the insect hotel beside the authors' ECMR
          curves (ecmr_hotel.json; their "RAGE" is our PGS) and any peer_cpp_*.json
          side-by-side points in RESULTS_DIR (docs/hotel.md#the-ecmr-study)
      RESULTS_DIR/figures/<domain>_<setting>.png  every other (domain, setting) found:
          each planner's return vs simulations (a user's own domain, Tiger, RockSample)
      RESULTS_DIR/table1.md                     Table 1: best return per planner/problem,
          and RAGE - POMCP in combined standard errors
    Each figure is drawn only when the results hold cells of its problem.

Our values are solid lines with SE error bars; the paper's (paper_results.json) are dashed,
faded lines in the same colours with a faint SE band. Missing cells are simply not drawn.
The random baseline (``--planner random``), where the results hold it, is each panel's
floor: a dotted horizontal line with its SE band when it ran at one budget, else a dotted
curve with error bars (its return does not depend on the budget, which only sets its
belief size).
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
PLANNER_LABELS = {"pomcp": "POMCP", "rage": "RAGE", "pgs": "PGS", "random": "Random"}
PLANNER_COLOURS = {"rage": "tab:red", "pomcp": "tab:blue", "pgs": "tab:green",
                   "random": "0.35"}
PLANNER_MARKERS = {"rage": "^", "pomcp": "s", "pgs": "D", "random": "x"}
FLOOR = "random"      # the baseline every figure draws as its floor (dotted)
PAPER_TABLE_SIMS = 131072
DODGE = 0.07          # octaves between our curves at the same budget


# ---- data -------------------------------------------------------------------------------
PACKAGED_PAPER_RESULTS = os.path.join(                      # airec_jax/data/
    os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "data", "paper_results.json")


PACKAGED_ECMR_HOTEL = os.path.join(os.path.dirname(PACKAGED_PAPER_RESULTS), "ecmr_hotel.json")
HOTEL_ECMR_SETTINGS = (("p50", 0.50), ("p65", 0.65), ("p75", 0.75), ("p85", 0.85))


def find_paper_results() -> Optional[str]:
    """The paper's values the package ships (airec_jax/data/paper_results.json: every
    point of its figures and its Table 1), or None if the file is missing."""
    return PACKAGED_PAPER_RESULTS if os.path.isfile(PACKAGED_PAPER_RESULTS) else None


def load_paper(path: Optional[str]) -> Optional[dict]:
    if not path:
        return None
    with open(path) as f:
        return json.load(f)


def load_results(results_dir: str) -> list:
    """Cell records (OUT/cells/*.json), or the rows of OUT/summary.csv if no cell files."""
    from airec_jax.experiments import sweep
    recs = sweep.collect(results_dir)
    if not recs:
        csv_path = os.path.join(results_dir, "summary.csv")
        if os.path.isfile(csv_path):
            recs = sweep.read_summary_csv(csv_path)
    return recs


def curves(records: list) -> dict:
    """{(domain, setting, planner): [(sims, mean, se), ...] sorted by sims}. A cell of a
    non-default rollout policy or generator is its own series, its planner named with the
    cell-name suffix (``pomcp-preferred``, ``pomcp-threefry13``)."""
    out = {}
    for r in records:
        try:
            pt = (int(r["sims"]), float(r["discounted_return_mean"]),
                  float(r["discounted_return_se"]))
        except (KeyError, TypeError, ValueError):
            continue
        if not math.isfinite(pt[1]):
            continue
        out.setdefault((r["domain"], r["setting"], series_name(r)), []).append(pt)
    return {k: sorted(v) for k, v in out.items()}


def series_name(record: dict) -> str:
    """The planner name of a record's series in :func:`curves`: the planner, with the
    cell-name suffix of a non-default rollout policy or generator (``pomcp-preferred``)."""
    from airec_jax.experiments.sweep_cells import record_variant
    from airec_jax.options import variant_suffix
    return record["planner"] + variant_suffix(record_variant(record))


def episode_counts(records: list) -> dict:
    """{(domain, setting, series name, sims): episodes} of the records (the keys of
    :func:`curves`, so a variant's cells do not overwrite the plain planner's)."""
    out = {}
    for r in records:
        try:
            out[(r["domain"], r["setting"], series_name(r), int(r["sims"]))] = \
                int(r["episodes"])
        except (KeyError, TypeError, ValueError):
            continue
    return out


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


def _draw_floor(ax, pts, colour="0.35"):
    """The random baseline's points as the panel's floor: one budget, a dotted horizontal
    line across the panel with its SE band; several, a dotted curve with error bars.
    Returns the budgets that should widen the x axis (none for a horizontal line)."""
    if not pts:
        return []
    if len(pts) == 1:
        _, y, e = pts[0]
        ax.axhspan(y - e, y + e, color=colour, alpha=0.10, linewidth=0, zorder=1)
        ax.axhline(y, color=colour, linestyle=":", linewidth=1.5, zorder=2)
        return []
    xs, ys, es = zip(*pts)
    ax.errorbar(xs, ys, yerr=es, color=colour, linestyle=":", marker="x", markersize=4,
                linewidth=1.5, capsize=2, zorder=2)
    return list(xs)


def _floor_handle(colour="0.35"):
    from matplotlib.lines import Line2D
    return Line2D([], [], color=colour, linestyle=":", linewidth=1.5,
                  label="random (floor)")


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
    floor = {lv: data.get(("maintenance", lv, FLOOR), []) for lv in LEVELS}
    have_floor = any(floor.values())
    for i, (ax, planner) in enumerate(zip(axes, planners)):
        drew, drew_ours = False, False
        for level in LEVELS:
            ours = data.get(("maintenance", level, planner), [])
            ref = paper_curve(paper, "maintenance", planner, level)
            c = LEVEL_COLOURS[level]
            _draw_floor(ax, floor[level], c)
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
    handles = level_handles + _style_handles(have_ours, have_paper) + (
        [_floor_handle("0.2")] if have_floor else [])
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
    have_floor = False
    for i, (ax, setting) in enumerate(zip(axes, settings)):
        xs, drew, drew_ours = [], False, False
        floor = data.get(("assembly", setting, FLOOR), [])
        xs += _draw_floor(ax, floor, PLANNER_COLOURS[FLOOR])
        have_floor |= bool(floor)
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
    if have_floor:
        handles.append(_floor_handle(PLANNER_COLOURS[FLOOR]))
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


def domain_label(domain: str) -> str:
    """A person's name for a domain: ``Maintenance``; a user's ``pkg.mod:ClassName`` is
    ``ClassName``."""
    return domain.rsplit(":", 1)[-1] if ":" in domain else domain.capitalize()


def figure_name(domain: str, setting: str) -> str:
    """File name of the figure of one (domain, setting): letters, digits, '-' and '_'."""
    import re
    stem = re.sub(r"[^A-Za-z0-9_-]+", "_", f"{domain_label(domain)}_{setting}").strip("_")
    return f"{stem.lower()}.png"


def plot_problem(data: dict, domain: str, setting: str, path: str, meta: str = "") -> str:
    """Any (domain, setting): each planner's average discounted return vs simulations."""
    from matplotlib.lines import Line2D
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    planners = [p for p in PLANNER_ORDER if (domain, setting, p) in data] + sorted(
        p for (d, st, p) in data if (d, st) == (domain, setting)
        and p not in PLANNER_ORDER and p != FLOOR)
    xs, handles = [], []
    floor = data.get((domain, setting, FLOOR), [])
    if floor:
        xs += _draw_floor(ax, floor, PLANNER_COLOURS[FLOOR])
        if not planners:          # nothing else: the floor's budgets set the axis
            xs += [p[0] for p in floor]
    for j, planner in enumerate(planners):
        pts = data[(domain, setting, planner)]
        colour = PLANNER_COLOURS.get(planner, f"C{j}")
        marker = PLANNER_MARKERS.get(planner, "o")
        _draw_ours(ax, pts, colour, marker, PLANNER_LABELS.get(planner, planner),
                   DODGE * (j - (len(planners) - 1) / 2))
        xs += [p[0] for p in pts]
        handles.append(Line2D([], [], color=colour, marker=marker, linewidth=1.6,
                              label=PLANNER_LABELS.get(planner, planner)))
    _setup_axis(ax, xs)
    ax.set_ylabel("Avg. discounted return")
    handles += _style_handles(bool(handles), False)
    if floor:
        handles.append(_floor_handle(PLANNER_COLOURS[FLOOR]))
    ax.legend(handles=handles, frameon=False)
    ax.set_title(f"{domain_label(domain)}, setting {setting}"
                 + (f"  ({meta})" if meta else ""), fontsize=11)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return path


def load_peer_points(results_dir: str) -> dict:
    """{(domain, setting, planner, "cpp"|"ours"): [(sims, mean, se)]} from the JSON files
    directly in ``results_dir``: the ``peer_cpp*.json`` of scripts/peer_cpp.py (both
    sides) and single runs of ``airec run --json`` (ours)."""
    out = {}
    if not os.path.isdir(results_dir):
        return out
    for name in sorted(os.listdir(results_dir)):
        if not name.endswith(".json"):
            continue
        try:
            with open(os.path.join(results_dir, name)) as fh:
                doc = json.load(fh)
        except (OSError, ValueError):
            continue
        if not isinstance(doc, dict):
            continue
        if all(k in doc for k in ("domain", "setting", "planner", "sims",
                                  "discounted_return_mean", "discounted_return_se")):
            out.setdefault((doc["domain"], doc["setting"], doc["planner"], "ours"), []).append(
                (int(doc["sims"]), float(doc["discounted_return_mean"]),
                 float(doc["discounted_return_se"])))
            continue
        for c in doc.get("cells", []) if name.startswith("peer_cpp") else []:
            for side in ("cpp", "ours"):
                r = c.get(side) or {}
                if r.get("discounted_return_mean") is None:
                    continue
                out.setdefault((c["domain"], c["setting"], c["planner"], side), []).append(
                    (int(c["sims"]), float(r["discounted_return_mean"]),
                     float(r["discounted_return_se"])))
    return {k: sorted(v) for k, v in out.items()}


def plot_hotel(data: dict, ecmr: Optional[dict], path: str, meta: str = "",
               peer: Optional[dict] = None) -> str:
    """The insect hotel, one panel per ECMR perception accuracy: our POMCP, PGS and RAGE
    (solid), the authors' ECMR curves (dashed; their "R" = RAGE without IRE = our PGS,
    drawn in PGS's colour) and the peer_cpp points (C++ run here, hollow; ours, filled
    diamonds-outlined)."""
    from matplotlib.lines import Line2D
    plt = _plt()
    fig, axes = plt.subplots(1, 4, figsize=(17, 4.6), sharey=True)
    peer = peer or {}
    xs_all = []
    for ax, (setting, acc) in zip(axes, HOTEL_ECMR_SETTINGS):
        xs = []
        for j, planner in enumerate(("pomcp", "pgs", "rage")):
            colour = PLANNER_COLOURS[planner]
            pts = data.get(("hotel", setting, planner), [])
            _draw_ours(ax, pts, colour, PLANNER_MARKERS[planner], None, DODGE * (j - 1))
            theirs = paper_curve(ecmr, "hotel", planner, setting)
            _draw_paper(ax, theirs, colour)
            for side, mk, fill in (("cpp", "o", "none"), ("ours", "D", colour)):
                pp = peer.get(("hotel", setting, planner, side), [])
                if pp:
                    px, py, pe = zip(*pp)
                    px = [x * 2.0 ** (DODGE * (1.5 if side == "ours" else -1.5)) for x in px]
                    ax.errorbar(px, py, yerr=pe, color=colour, marker=mk, mfc=fill,
                                markersize=7, linestyle="none", capsize=3, zorder=4)
                    xs += list(px)
            xs += [p[0] for p in pts] + [p[0] for p in theirs]
        xs_all += xs
        _setup_axis(ax, xs)
        ax.set_title(f"perceive {acc:.2f} (setting {setting})", fontsize=11)
        if not any(data.get(("hotel", setting, p)) for p in ("pomcp", "pgs", "rage")):
            ax.text(0.5, 0.04, "no sweep results of ours yet", transform=ax.transAxes,
                    ha="center", va="bottom", color="0.45", fontsize=9)
    axes[0].set_ylabel("Avg. discounted return")
    handles = [Line2D([], [], color=PLANNER_COLOURS[p], linewidth=1.6, marker=PLANNER_MARKERS[p],
                      label=l) for p, l in (("pomcp", "POMCP"), ("pgs", "PGS (their \"RAGE\", "
                                                                    "fTable 0)"),
                                            ("rage", "RAGE (PGS + IRE; ours only)"))]
    handles += [Line2D([], [], color="0.2", linewidth=1.6, label="ours, sweep (mean \u00b1 SE)"),
                Line2D([], [], color="0.2", linewidth=1.3, linestyle="--", alpha=0.55,
                       label="authors' ECMR files (\u00b1 SE band; start-state leak)"),
                Line2D([], [], color="0.2", marker="o", mfc="none", linestyle="none",
                       label="C++ run here, leak patched (peer_cpp)"),
                Line2D([], [], color="0.2", marker="D", linestyle="none",
                       label="ours beside it (peer_cpp, airec run)")]
    fig.legend(handles=handles, loc="lower center", ncol=4, frameon=False, fontsize=9)
    fig.suptitle("Insect hotel" + (f"  ({meta})" if meta else ""), fontsize=12)
    fig.tight_layout(rect=(0, 0.12, 1, 0.95))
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


def table1(data: dict, paper: Optional[dict], meta: str = "",
           episodes: Optional[dict] = None) -> str:
    """Markdown Table 1: Problem | Planner | ours (best, largest budget) | paper, then
    RAGE - POMCP in combined standard errors per problem. ``episodes``: {(domain,
    setting, planner, sims): episodes} (shown with the largest budget's value). The
    paper's problems are listed when the results hold Maintenance or Assembly cells."""
    episodes = episodes or {}
    paper_rows = {}
    for row in (paper or {}).get("table1_best", []):
        key = (row["problem"], row.get("setting"))
        paper_rows[key] = row
    # The paper's problems (with its values) whenever the results hold either of its
    # domains; a folder of other domains lists only what it holds.
    papers = bool({k[0] for k in data} & {"maintenance", "assembly"})
    problems = [("maintenance", lv, f"Maintenance, {lv.capitalize()}") for lv in LEVELS
                if papers]
    asm = sorted({k[1] for k in data if k[0] == "assembly"},
                 key=lambda s: (s != "default", s)) or ["default"]
    for s in asm if papers else ():
        problems.append(("assembly", s, "Assembly" if asm == ["default"]
                         else f"Assembly ({s})"))
    listed = {(d, s) for d, s, _ in problems}
    for d, s in sorted({(k[0], k[1]) for k in data} - listed):
        problems.append((d, s, f"{domain_label(d)}, {s}"))
    have_pgs = any(k[2] == "pgs" for k in data)
    planners = ["pomcp", "rage"] + (["pgs"] if have_pgs else []) + (
        [FLOOR] if any(k[2] == FLOOR for k in data) else [])

    lines = [
        "# Table 1: performance summary",
        "",
        "Average discounted return \u00b1 standard error. *Ours, best*: the budget with the "
        "highest mean among those run to the most episodes (its simulations per step in "
        "brackets; picking the maximum of noisy means flatters it slightly). *Ours, "
        "largest*: the largest budget run. *Paper*: its Table 1, whose values are the "
        f"{PAPER_TABLE_SIMS}-simulation points of its figures."
        + (f" Ours: {meta}." if meta else ""),
        "",
        "| Problem | Planner | Ours, best (sims) | Ours, largest (sims, episodes) | Paper "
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
                # Best among the budgets run to the most episodes: a cell still being
                # played (fewer episodes, a wider SE) does not win on a lucky start.
                counts = {p[0]: episodes.get((domain, setting, planner, p[0])) for p in pts}
                most = max((c for c in counts.values() if c is not None), default=None)
                full = [p for p in pts if most is None or counts[p[0]] == most]
                best = max(full, key=lambda p: p[1])
                last = pts[-1]
                ours_best = _fmt(best[1], best[2], best[0])
                ours_last = _fmt(last[1], last[2], last[0])
                n = episodes.get((domain, setting, planner, last[0]))
                if n is not None:
                    ours_last = ours_last[:-1] + f", {n} ep)"
            else:
                ours_best = ours_last = "\u2014"
            paper_val = _fmt(ref[0], ref[1], paper=True) if ref else "\u2014"
            rows.append((PLANNER_LABELS[planner], ours_best, ours_last, paper_val))
        for j, (pl, a, b, c) in enumerate(rows):
            lines.append(f"| {label if j == 0 else ''} | {pl} | {a} | {b} | {c} |")
    lines += _differences(data, problems, paper_rows, episodes)
    if not paper:
        lines += ["", "The paper's values were not available (no paper_results.json)."]
    lines.append("")
    return "\n".join(lines)


def combined_se_units(a: tuple, b: tuple) -> float:
    """(mean_a - mean_b) / sqrt(se_a^2 + se_b^2) for (mean, se) pairs (NaN if both SEs
    are 0)."""
    se = math.hypot(a[1], b[1])
    return (a[0] - b[0]) / se if se > 0 else float("nan")


def _differences(data, problems, paper_rows, episodes) -> list:
    """RAGE - POMCP, and PGS - POMCP where the results hold PGS cells, at the largest
    budget both ran, in combined standard errors, beside the paper's (its Table 1)."""
    out = _differences_of("rage", data, problems, paper_rows, episodes)
    if any(k[2] == "pgs" for k in data):
        out += _differences_of("pgs", data, problems, paper_rows, episodes)
    return out


def _differences_of(planner, data, problems, paper_rows, episodes) -> list:
    rows = []
    for domain, setting, label in problems:
        other = {p[0]: p for p in data.get((domain, setting, planner), [])}
        pomcp = {p[0]: p for p in data.get((domain, setting, "pomcp"), [])}
        common = sorted(set(other) & set(pomcp))
        if not common:
            continue
        n = common[-1]
        r, p = other[n][1:], pomcp[n][1:]
        eps = "/".join(str(episodes[k]) for k in ((domain, setting, "pomcp", n),
                                                   (domain, setting, planner, n))
                       if k in episodes)
        prow = paper_rows.get((domain, setting)) or (
            paper_rows.get((domain, None)) if domain == "assembly" else None)
        ref = "\u2014"
        if prow and prow.get(planner) and prow.get("pomcp"):
            pr, pp = prow[planner], prow["pomcp"]
            ref = f"{pr[0] - pp[0]:+.2f} ({combined_se_units(pr, pp):+.1f} SE)"
        rows.append(f"| {label} | {n} | {eps or '?'} | {r[0] - p[0]:+.2f} | "
                    f"{combined_se_units(r, p):+.1f} | {ref} |")
    if not rows:
        return []
    name = PLANNER_LABELS[planner]
    return ["", f"{name} \u2212 POMCP at the largest budget both planners ran, in combined "
            f"standard errors, (mean_{name} \u2212 mean_POMCP) / sqrt(SE_{name}\u00b2 + "
            "SE_POMCP\u00b2); the paper's from its Table 1.", "",
            f"| Problem | sims | episodes (POMCP/{name}) | {name} \u2212 POMCP | in SE | paper |",
            "|---|---|---|---|---|---|", *rows]


def make_all(results_dir: str, paper_path: Optional[str] = None) -> list:
    """Write the figures and Table 1 for ``results_dir``; returns the written paths."""
    records = load_results(results_dir)
    data = curves(records)
    paper = load_paper(paper_path)
    meta = _meta(records)

    def meta_of(domain, setting=None):
        # a figure's title counts the episodes and seeds of its own cells only
        return _meta([r for r in records if r.get("domain") == domain
                      and (setting is None or r.get("setting") == setting)])
    fig_dir = os.path.join(results_dir, "figures")
    domains = {k[0] for k in data}
    written = []
    peer = load_peer_points(results_dir)
    if "hotel" in domains or any(k[0] == "hotel" for k in peer):
        ecmr = load_paper(PACKAGED_ECMR_HOTEL if os.path.isfile(PACKAGED_ECMR_HOTEL) else None)
        written.append(plot_hotel(data, ecmr, os.path.join(fig_dir, "hotel_ecmr.png"),
                                  meta_of("hotel"), peer))
    if "maintenance" in domains:
        written.append(plot_maintenance(
            data, paper, os.path.join(fig_dir, "fig1_maintenance.png"),
            meta_of("maintenance")))
    if "assembly" in domains:
        written.append(plot_assembly(
            data, paper, os.path.join(fig_dir, "fig3_assembly.png"), meta_of("assembly")))
    for domain, setting in sorted({(k[0], k[1]) for k in data}):
        if domain not in ("maintenance", "assembly"):
            written.append(plot_problem(
                data, domain, setting,
                os.path.join(fig_dir, figure_name(domain, setting)), meta_of(domain, setting)))
    table_path = os.path.join(results_dir, "table1.md")
    write_text_atomic(table_path, table1_of(records, paper, data, meta))
    written.append(table_path)
    return written


def table1_of(records: list, paper: Optional[dict], data: Optional[dict] = None,
              meta: Optional[str] = None) -> str:
    """Table 1 (as ``table1.md`` holds it) of the cell records of a results folder
    (:func:`load_results`); ``data`` and ``meta`` are derived from them unless given."""
    return table1(curves(records) if data is None else data, paper,
                  _meta(records) if meta is None else meta, episode_counts(records))
