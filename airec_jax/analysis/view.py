"""``airec view RUN.json [--episode I] [--out FILE]``: one figure per traced episode.

    add_view_parser(subparsers)    the ``view`` sub-command (sets func=main_view)
    main_view(args) -> 0           bad input: one line ``airec: error: ...``, exit 2
    render(trace_episode, domain_name, out_base, run_info=None) -> [png, html]

Each figure shows, on one time axis (robot steps): the worker's true activity, the
robot's actions (named) and their rewards, the belief size (reinvigorated steps marked),
and per intention variable a heat map of the belief's posterior with the truth marked:
a white dot where the belief gives the true value >= 0.9, a red ring where it does not
(a small grey dot on "none" where nothing is needed).
Dotted vertical lines mark the steps where a need arises (a "needed next" variable takes
a value); a legend under the figure names every marker, and the observations the robot
received have their own row. The title gives the episode's discounted return (the run's
own figure, as every other output reports it) and the undiscounted sum. The HTML page is
self-contained: the PNG inline (base64), the legend in words, a metrics table
(airec_jax/model/intentions.py) and a per-step table (observations included).

Trace episode format (one entry of the run JSON's "traces", no padding): {"steps": n,
"actions", "action_names", "observations", "rewards", "activity", "activity_names"
(optional), "root_visits", "q_values", "belief_size", "reinvigorated", "intentions":
{VAR: {"labels", "posterior": [n][k], "truth": [n], "need" (optional)}}}. Only "steps",
"actions" and "rewards" are required; the rest is drawn where present.
"""
from __future__ import annotations

import base64
import html
import io
import json
import math
import os
import sys

import numpy as np

from airec_jax.model import intentions as intent_lib

# Activity names where the trace has none (docs/models.md#maintenance-state, #assembly-state).
ACTIVITY_NAMES = {
    "maintenance": ("none", "inspect", "screw", "replace", "done"),
    "assembly": ("none", "wait", "assemble", "glue"),
}
THRESHOLD = intent_lib.THRESHOLD


class ViewError(ValueError):
    """A problem with the input, reported as one line."""


# ---- input --------------------------------------------------------------------------------
def _fail(msg):
    sys.stderr.write(f"airec: error: {msg}\n")
    raise SystemExit(2)


def load_run(path: str) -> dict:
    """The run JSON with "traces" as a list of episodes; ViewError on bad input."""
    if not os.path.isfile(path):
        raise ViewError(f"{path}: no such file")
    try:
        with open(path, encoding="utf-8") as fh:
            run = json.load(fh)
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ViewError(f"{path} is not JSON ({e})") from None
    if not isinstance(run, dict):
        raise ViewError(f"{path}: expected a JSON object with \"traces\"")
    traces = run.get("traces")
    if isinstance(traces, dict):               # the older layout: padded [E][T] arrays
        traces = _from_padded(traces)
    if not isinstance(traces, list) or not traces:
        raise ViewError(f"{path} has no traces (record them with airec run --traces)")
    for i, t in enumerate(traces):
        if not isinstance(t, dict) or not all(k in t for k in ("steps", "actions", "rewards")):
            raise ViewError(f"{path}: trace {i} lacks steps/actions/rewards")
    return dict(run, traces=traces)


def _from_padded(tr: dict) -> list:
    """{"actions": [E][T] (-1 after the end), ...} -> a list of episodes."""
    acts = tr.get("actions") or []
    out = []
    for e, a in enumerate(acts):
        n = sum(1 for x in a if x >= 0)
        ep = {"steps": n}
        for k, v in tr.items():
            if isinstance(v, list) and e < len(v) and isinstance(v[e], list):
                ep[k] = v[e][:n]
        out.append(ep)
    return out


# ---- figure ---------------------------------------------------------------------------------
def _series(ep, key, n, default=None):
    v = ep.get(key)
    if v is None:
        return default
    return list(v)[:n]


def _activity_names(ep, domain_name, acts):
    names = ep.get("activity_names")
    top = max([a for a in acts if a is not None and a >= 0] + [0])
    if names and isinstance(names[0], str) and len(names) == len(acts):
        table = {}
        for a, nm in zip(acts, names):      # per-step names
            table.setdefault(a, nm)
        return [table.get(i, str(i)) for i in range(top + 1)]
    base = list(ACTIVITY_NAMES.get(domain_name, ()))
    return base + [str(i) for i in range(len(base), top + 1)]


def render(trace_episode: dict, domain_name: str, out_base: str,
           run_info: dict | None = None) -> list:
    """Write ``out_base``.png and ``out_base``.html for one trace episode; returns the
    two paths."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = trace_episode
    n = int(ep["steps"])
    if n <= 0:
        raise ViewError("the episode has no steps")
    steps = np.arange(n)
    actions = [int(a) for a in _series(ep, "actions", n)]
    rewards = [float(r) for r in _series(ep, "rewards", n)]
    per_step_names = _series(ep, "action_names", n)
    if per_step_names and len(per_step_names) == n:
        aname = {a: str(nm) for a, nm in zip(actions, per_step_names)}
    else:
        aname = {a: f"action {a}" for a in actions}
    activity = _series(ep, "activity", n)
    observations = _series(ep, "observations", n)
    belief = _series(ep, "belief_size", n)
    reinv = _series(ep, "reinvigorated", n)
    block = ep.get("intentions") or {}
    metrics = intent_lib.episode_metrics(block) if block else {}

    # Need onsets, for the vertical markers.
    onsets = set()
    for e in block.values():
        if e.get("need"):
            y = list(e["truth"])[:n]
            onsets |= {t for t in range(n) if y[t] >= 0 and (t == 0 or y[t - 1] != y[t])}

    used = sorted(set(actions))
    act_names = _activity_names(ep, domain_name, activity or [])
    panels = []
    if activity is not None:
        panels.append(("activity", 0.35 + 0.22 * len(act_names)))
    panels.append(("actions", 0.35 + 0.22 * len(used)))
    obs_used = sorted({int(z) for z in observations}) if observations else []
    if obs_used:
        panels.append(("observations", 0.35 + 0.22 * len(obs_used)))
    panels.append(("rewards", 1.1))
    if belief is not None:
        panels.append(("belief", 0.9))
    for name, e in block.items():
        panels.append((f"var:{name}", 0.4 + 0.24 * len(e["labels"])))
    width = min(max(9.0, 3.2 + 0.11 * n), 24.0)
    height = sum(h for _, h in panels) + 1.7        # + the marker legend at the bottom
    fig, axes = plt.subplots(len(panels), 1, sharex=True, figsize=(width, height),
                             gridspec_kw={"height_ratios": [h for _, h in panels]},
                             squeeze=False)
    axes = axes[:, 0]
    tab = plt.get_cmap("tab10")
    for ax, (kind, _) in zip(axes, panels):
        for t in onsets:
            ax.axvline(t - 0.5, color="0.35", lw=0.8, ls=":", zorder=0)
        if kind == "activity":
            y = np.array([a if a is not None else -1 for a in activity], float)
            y[y < 0] = np.nan
            ax.step(steps, y, where="mid", color="0.3", lw=1.2)
            ax.scatter(steps, y, c=[tab(int(v) % 10) for v in np.nan_to_num(y)], s=18, zorder=3)
            ax.set_yticks(range(len(act_names)), act_names, fontsize=8)
            ax.set_ylim(-0.6, len(act_names) - 0.4)
            ax.set_ylabel("worker", fontsize=9)
        elif kind == "actions":
            row = {a: i for i, a in enumerate(used)}
            y = [row[a] for a in actions]
            colours = [tab(row[a] % 10) for a in actions]
            ax.scatter(steps, y, c=colours, marker="s", s=22, zorder=3)
            ax.set_yticks(range(len(used)), [aname[a] for a in used], fontsize=8)
            ax.set_ylim(-0.6, len(used) - 0.4)
            ax.set_ylabel("robot", fontsize=9)
        elif kind == "observations":
            row = {z: i for i, z in enumerate(obs_used)}
            ax.scatter(steps, [row[int(z)] for z in observations], marker="D", s=14,
                       color="0.25", zorder=3)
            ax.set_yticks(range(len(obs_used)), [f"obs {z}" for z in obs_used],
                          fontsize=8)
            ax.set_ylim(-0.6, len(obs_used) - 0.4)
            ax.set_ylabel("observed", fontsize=9)
        elif kind == "rewards":
            r = np.array(rewards)
            ax.bar(steps, r, color=np.where(r >= 0, "tab:green", "tab:red"), width=0.8)
            ax.axhline(0, color="0.5", lw=0.6)
            ax.set_ylabel("reward", fontsize=9)
            ax.tick_params(axis="y", labelsize=8)
        elif kind == "belief":
            b = np.array([float(x) for x in belief])
            ax.plot(steps, b, color="tab:purple", lw=1.2)
            if reinv is not None:
                hit = [t for t in range(min(n, len(reinv))) if reinv[t]]
                ax.scatter(hit, b[hit], marker="^", s=14, color="tab:orange", zorder=3)
            if np.all(b > 0) and b.max() / max(b.min(), 1) > 20:
                ax.set_yscale("log")
            ax.set_ylabel("particles", fontsize=9)
            ax.tick_params(axis="y", labelsize=8)
        else:
            name = kind[4:]
            e = block[name]
            labels = list(e["labels"])
            P = np.zeros((n, len(labels)))
            post = list(e["posterior"])[:n]
            if post:
                P[:len(post)] = np.asarray(post, float)
            ax.imshow(P.T, aspect="auto", origin="lower", cmap="Blues", vmin=0, vmax=1,
                      interpolation="nearest", extent=(-0.5, n - 0.5, -0.5, len(labels) - 0.5))
            y = np.full(n, -1)
            y_given = list(e["truth"])[:n]
            y[:len(y_given)] = y_given
            none_col = len(labels) - 1 if labels and labels[-1] == "none" else None
            row = np.maximum(y, 0)
            ok = y >= 0                          # a value: dot or ring
            if none_col is not None:             # "nothing needed": a small grey mark
                nn = y < 0
                ax.scatter(steps[nn], np.full(nn.sum(), none_col), s=5, color="0.55",
                           zorder=3)
            known = np.zeros(n, bool)
            known[ok] = P[steps[ok], row[ok]] >= THRESHOLD
            ax.scatter(steps[ok & known], row[ok & known], s=16, color="white",
                       edgecolors="black", linewidths=0.6, zorder=3)
            ax.scatter(steps[ok & ~known], row[ok & ~known], s=26, facecolors="none",
                       edgecolors="red", linewidths=1.1, zorder=3)
            ax.set_yticks(range(len(labels)), labels, fontsize=8)
            m = metrics.get(name, {})
            bits = [f"acc {m['accuracy']:.2f}" if _finite(m.get("accuracy")) else None,
                    f"lead {m['lead_time']:+.1f}" if _finite(m.get("lead_time")) else None]
            bits = ", ".join(b for b in bits if b)
            ax.set_ylabel(name, fontsize=9)
            ax.set_title(f"belief over {name!s}" + (f" ({bits})" if bits else ""),
                         fontsize=8, loc="left", pad=2)
        ax.grid(axis="x", color="0.9", lw=0.5)
        ax.set_axisbelow(True)
    axes[-1].set_xlim(-0.5, n - 0.5)
    from matplotlib.ticker import FixedLocator       # steps are whole: integer ticks
    axes[-1].xaxis.set_major_locator(FixedLocator(range(0, n, max(1, -(-n // 20)))))
    axes[-1].set_xlabel("robot step")
    fig.legend(handles=_marker_legend(bool(block), bool(onsets), reinv is not None),
               loc="lower right", ncol=3, fontsize=7, frameon=False,
               bbox_to_anchor=(1 - 0.25 / width, 0.0))
    import textwrap                     # a narrow figure (a short episode) wraps it
    fig.suptitle("\n".join(textwrap.wrap(_title(ep, domain_name, run_info),
                                         max(40, int(width * 10.5)))),
                 fontsize=10, x=0.01, ha="left")
    # Margins in inches (tight_layout would draw the figure a second time).
    fig.subplots_adjust(left=1.75 / width, right=1 - 0.25 / width, bottom=1.05 / height,
                        top=1 - 0.5 / height, hspace=0.45 * len(panels) / max(height - 1.7, 1))
    os.makedirs(os.path.dirname(os.path.abspath(out_base)), exist_ok=True)
    png = out_base + ".png"
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    data = buf.getvalue()
    # Atomic writes (airec_jax.io): a Ctrl-C or a full disk leaves no half-written
    # file, and a device or FIFO at the path is refused, not replaced.
    from airec_jax.io import write_bytes_atomic, write_text_atomic
    write_bytes_atomic(png, data)
    page = out_base + ".html"
    write_text_atomic(page, _html(ep, domain_name, run_info, data, metrics, aname, actions,
                                  rewards, activity, act_names, belief, reinv, block, n))
    return [png, page]


def _marker_legend(beliefs: bool, needs: bool, belief_panel: bool) -> list:
    """What each marker of the figure means (the same words as the HTML legend)."""
    from matplotlib.lines import Line2D
    hs = [Line2D([], [], marker="s", ls="", color="tab:blue", markersize=5,
                 label="robot action"),
          Line2D([], [], marker="D", ls="", color="0.25", markersize=4,
                 label="observation the robot received")]
    if belief_panel:
        hs.append(Line2D([], [], marker="^", ls="", color="tab:orange", markersize=5,
                         label="belief reinvigorated"))
    if beliefs:
        hs += [Line2D([], [], marker="o", ls="", markerfacecolor="white",
                      markeredgecolor="black", markersize=5,
                      label=f"truth, belief on it >= {THRESHOLD:g}"),
               Line2D([], [], marker="o", ls="", markerfacecolor="none",
                      markeredgecolor="red", markersize=6,
                      label=f"truth, belief on it < {THRESHOLD:g}"),
               Line2D([], [], marker="o", ls="", color="0.55", markersize=3,
                      label="nothing needed (none)")]
    if needs:
        hs.append(Line2D([], [], color="0.35", lw=0.8, ls=":", label="a need arises"))
    return hs


def _finite(x):
    return x is not None and isinstance(x, (int, float)) and math.isfinite(x)


def _title(ep, domain_name, run_info):
    info = run_info or {}
    # a user's domain "package.module:ClassName" is named by its class
    parts = [str(domain_name).rsplit(":", 1)[-1]]
    for k in ("setting", "planner"):
        if info.get(k):
            parts.append(str(info[k]))
    if info.get("sims"):
        parts.append(f"{info['sims']} sims")
    if "episode" in info:
        parts.append(f"episode {info['episode']}")
    r = [float(x) for x in ep.get("rewards", [])][:int(ep["steps"])]
    # The discounted return, as every other output reports it (the run's own figure
    # for this episode); the plain sum of rewards only when the run does not say.
    if _finite(info.get("discounted_return")):
        ret = (f"discounted return {info['discounted_return']:.2f} (undiscounted "
               f"{sum(r):.1f})")
    else:
        ret = f"undiscounted return {sum(r):.1f}"
    parts.append(f"{int(ep['steps'])} steps, {ret}")
    return " | ".join(parts)


def _fmt(x, spec=".2f"):
    return format(x, spec) if _finite(x) else "–"


def _html(ep, domain_name, run_info, png, metrics, aname, actions, rewards, activity,
          act_names, belief, reinv, block, n):
    esc = html.escape
    rows = []
    for name, m in metrics.items():
        rec = (f"{m['recognised']}/{m['needs']}" if "needs" in m else "–")
        rows.append(f"<tr><td>{esc(name)}</td><td>{_fmt(m['accuracy'])}</td>"
                    f"<td>{_fmt(m['log_loss'])}</td><td>{_fmt(m['brier'])}</td>"
                    f"<td>{_fmt(m['lead_time'], '+.1f')}</td><td>{rec}</td></tr>")
    metric_table = ("<table><tr><th>variable</th><th>accuracy</th><th>log-loss</th>"
                    "<th>Brier</th><th>lead time</th><th>needs recognised</th></tr>"
                    + "".join(rows) + "</table>") if rows else "<p>No intention readout.</p>"
    names = list(block)
    obs = ep.get("observations")
    head = ("<tr><th>step</th><th>worker</th><th>robot action</th>"
            + ("<th>observation</th>" if obs is not None else "") + "<th>reward</th>"
            + ("<th>particles</th>" if belief is not None else "")
            + "".join(f"<th>{esc(v)}: belief (p) / truth</th>" for v in names) + "</tr>")
    body = []
    for t in range(n):
        act = activity[t] if activity is not None and t < len(activity) else None
        wk = (act_names[act] if act is not None and 0 <= act < len(act_names) else "–")
        cells = [str(t), esc(wk), esc(aname[actions[t]])]
        if obs is not None:
            cells.append(str(obs[t]) if t < len(obs) else "–")
        cells.append(f"{rewards[t]:+.1f}")
        if belief is not None:
            star = " ↻" if reinv is not None and t < len(reinv) and reinv[t] else ""
            cells.append(f"{belief[t]}{star}")
        for v in names:
            e = block[v]
            labels = list(e["labels"])
            post = list(e["posterior"])
            y = list(e["truth"])[t] if t < len(e["truth"]) else -1
            if t < len(post) and len(post[t]):
                k = int(np.argmax(post[t]))
                guess = f"{esc(labels[k])} ({post[t][k]:.2f})"
            else:
                guess = "–"
            truth = esc(labels[y]) if 0 <= y < len(labels) else "none"
            cls = ' class="hit"' if 0 <= y < len(labels) and t < len(post) and \
                post[t][y] >= THRESHOLD else ""
            cells.append(f"<span{cls}>{guess} / {truth}</span>")
        body.append("<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
    title = esc(_title(ep, domain_name, run_info))
    img = base64.b64encode(png).decode("ascii")
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<style>
body {{ font-family: sans-serif; margin: 1.2em; color: #222; }}
img {{ max-width: 100%; border: 1px solid #ddd; }}
table {{ border-collapse: collapse; font-size: 0.85em; margin: 0.6em 0; }}
td, th {{ border: 1px solid #ccc; padding: 2px 6px; text-align: left; }}
th {{ background: #f2f2f2; }}
.hit {{ font-weight: bold; color: #0a5; }}
.legend {{ font-size: 0.9em; max-width: 60em; }}
</style></head><body>
<h2>{title}</h2>
<img alt="episode figure" src="data:image/png;base64,{img}">
<div class="legend"><p><b>How to read it.</b> Top: the worker's true activity; the robot's
actions, named (squares); the observation it received after each (diamonds: its index in
the domain's observation space); the rewards (green gain, red cost); the number of belief particles
(orange triangles: reinvigorated by local moves). Then one heat map per intention variable:
the share of particles on each value, step by step (dark = certain). The truth is marked:
a <b>white dot</b> where the belief gives it &ge; {THRESHOLD:g}, a <b>red ring</b> where it
does not, a small grey dot on "none" where nothing is needed. Dotted vertical lines: a need arises (the worker starts needing a value).</p>
<p><b>Metrics</b> (over steps where the truth is defined): accuracy of the most likely value,
log-loss and Brier score against the truth; lead time = steps between the belief first
reaching {THRESHOLD:g} on a needed value and the need arising (negative: learnt late).</p></div>
{metric_table}
<details><summary>Step by step ({n} steps)</summary>
<table>{head}{''.join(body)}</table></details>
</body></html>
"""


# ---- command line ---------------------------------------------------------------------------
def add_view_parser(subparsers):
    p = subparsers.add_parser(
        "view", help="draw a traced run's episodes: PNG and a self-contained HTML page")
    p.add_argument("run", metavar="RUN.json", help="a run summary written with --traces")
    p.add_argument("--episode", type=int, default=None,
                   help="draw only this episode (0-based; default: all)")
    p.add_argument("--out", default=None, metavar="FILE",
                   help="output base name (.png/.html are added; with several "
                        "episodes _epI is appended); default: next to RUN.json")
    p.set_defaults(func=main_view)
    return p


def _out_base(args, index, several):
    if args.out:
        base = args.out
        for ext in (".png", ".html", ".htm"):
            if base.lower().endswith(ext):
                base = base[:-len(ext)]
        return f"{base}_ep{index}" if several else base
    root = args.run[:-5] if args.run.lower().endswith(".json") else args.run
    return f"{root}_ep{index}"


def main_view(args) -> int:
    from airec_jax.io import OutputError, check_output_file
    from airec_jax.options import ConfigError
    if args.out is not None and not args.out:   # _out_base would fall back to the default
        _fail("--out must be a non-empty path, got ''")
    try:
        run = load_run(args.run)
    except ViewError as e:
        _fail(str(e))
    traces = run["traces"]
    if args.episode is not None:
        if not 0 <= args.episode < len(traces):
            _fail(f"--episode {args.episode} is out of range: {args.run} has "
                  f"{len(traces)} episode(s), 0..{len(traces) - 1}")
        chosen = [args.episode]
    else:
        chosen = list(range(len(traces)))
    domain = str(run.get("domain", "domain"))
    info = {k: run.get(k) for k in ("setting", "planner", "sims")}
    returns = run.get("episode_returns")
    first = run.get("first_episode") or 0
    try:                            # every output path, before drawing anything
        for i in chosen:
            for ext in (".png", ".html"):
                check_output_file(_out_base(args, i, len(chosen) > 1) + ext,
                                  "--out" if args.out else "output", make_folder=True)
    except ConfigError as e:
        _fail(str(e))
    for i in chosen:
        ret = returns[i] if isinstance(returns, list) and i < len(returns) else None
        try:
            paths = render(traces[i], domain, _out_base(args, i, len(chosen) > 1),
                           dict(info, episode=first + i, discounted_return=ret))
        except OutputError as e:            # a full disk: one line, exit 1
            sys.stderr.write(f"airec: error: {e}\n")
            raise SystemExit(1)
        except (ViewError, KeyError, TypeError, ValueError, IndexError) as e:
            _fail(f"{args.run}: episode {i} cannot be drawn: {type(e).__name__}: {e}")
        for p in paths:
            print(p)
    return 0
