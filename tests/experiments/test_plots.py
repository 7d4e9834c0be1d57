"""``airec plot``: figures and Table 1 from a (fabricated) results folder."""
import json
import math
import os
import subprocess
import sys

import pytest

from tests.helpers import airec_in_process, assert_one_line_cli_error, load_script

from airec_jax.experiments import plots, sweep
from airec_jax.io import write_json_atomic

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
# The copy the package ships, else the test copy.
PAPER = plots.find_paper_results() or os.path.join(REPO, "tests", "data",
                                                   "paper_results.json")
TEAM_COPY = os.path.join(REPO, "..", "shared", "paper", "paper_results.json")


@pytest.mark.skipif(not os.path.isfile(TEAM_COPY), reason="no team copy beside the repo")
def test_the_packaged_paper_values_are_the_papers():
    # A developer's check: the values the package ships equal the team's extraction.
    with open(plots.PACKAGED_PAPER_RESULTS, "rb") as a, open(TEAM_COPY, "rb") as b:
        assert a.read() == b.read()
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def fake_cell(out, domain, setting, planner, sims, mean, se=1.0, episodes=100):
    """A consistent cell file whose returns have this mean and standard error (half the
    episodes at mean + d, half at mean - d; ``episodes`` even)."""
    from airec_jax.experiments.sweep_cells import cell_statistics
    rec = {k: 0.0 for k in sweep.CSV_COLUMNS}
    cell = sweep.Cell(domain, setting, planner, sims, episodes, 0)
    d = se * episodes ** 0.5
    returns = [mean + d, mean - d] * (episodes // 2)
    arrays = {"episode_returns": returns, "episode_undiscounted_returns": returns,
              "episode_steps": [10] * episodes, "episode_terminal": [False] * episodes,
              "episode_belief_empty": [False] * episodes, "episode_intentions": {}}
    rec.update(domain=domain, setting=setting, planner=planner, sims=sims,
               episodes=episodes, seed=0, git_commit="g", jax_version="j", device="cpu",
               cell=cell.identity(), cell_hash=cell.hash, **arrays,
               **cell_statistics(arrays))
    write_json_atomic(sweep.cell_path(str(out), cell), rec)


@pytest.fixture
def results(tmp_path):
    """Maintenance with one curve missing (high RAGE) and PGS on low; Assembly."""
    for lv, base in (("low", -30.0), ("medium", -27.0), ("high", -24.0)):
        for k, sims in enumerate((32, 64, 128, 256)):
            fake_cell(tmp_path, "maintenance", lv, "pomcp", sims, base + k)
            if lv != "high":
                fake_cell(tmp_path, "maintenance", lv, "rage", sims, base / 2 + k, 0.8)
    fake_cell(tmp_path, "maintenance", "low", "pgs", 64, -20.0)
    for planner, base in (("pomcp", -29.0), ("rage", -25.0)):
        for k, sims in enumerate((256, 512)):
            fake_cell(tmp_path, "assembly", "default", planner, sims, base + 3 * k)
    # ... plus a corrupt cell file, which must be ignored, not crash the plot
    with open(os.path.join(tmp_path, "cells", "assembly-default-rage-1024.json"), "w") as f:
        f.write('{"domain": "assembly", "sims": 10')
    return tmp_path


def check_png(path):
    assert os.path.isfile(path), path
    with open(path, "rb") as f:
        assert f.read(8) == PNG_MAGIC
    assert os.path.getsize(path) > 10_000


def test_make_all_writes_figures_and_table(results):
    written = plots.make_all(str(results), PAPER)
    fig1 = os.path.join(results, "figures", "fig1_maintenance.png")
    fig3 = os.path.join(results, "figures", "fig3_assembly.png")
    table = os.path.join(results, "table1.md")
    assert written == [fig1, fig3, table]
    check_png(fig1)
    check_png(fig3)
    text = open(table).read()
    lines = [ln for ln in text.splitlines() if ln.startswith("| ")]
    assert lines[0].startswith("| Problem | Planner |")
    body = [ln.split("|")[1:-1] for ln in lines[1:] if not ln.startswith("|---")]
    body = [[c.strip() for c in row] for row in body]
    # best of Maintenance low POMCP: -27 at 256 sims, largest budget also 256
    low_pomcp = body[0]
    assert low_pomcp[:2] == ["Maintenance, Low", "POMCP"]
    assert low_pomcp[2] == "-27.00 \u00b1 1.00 (256)"
    assert low_pomcp[3] == "-27.00 \u00b1 1.00 (256, 100 ep)"
    planners = [row[1] for row in body]
    assert planners.count("PGS") >= 1
    # the high-expertise RAGE curve is missing: ours "—", the paper's still shown
    high = [row for row in body if row[1] == "RAGE"][2]
    assert high[2] == "\u2014"
    if PAPER:
        assert low_pomcp[4] == "-21.52 \u00b1 1.462"
        assert high[4] == "-7.322 \u00b1 0.846"
        asm = [row for row in body if row[0] == "Assembly"][0]
        assert asm[1] == "POMCP" and asm[2] == "-26.00 \u00b1 1.00 (512)"
        assert asm[4] == "-11.45 \u00b1 0.474"
    # RAGE - POMCP in combined SE, by hand: low at 256 sims, RAGE -15 + 3 = -12 +- 0.8,
    # POMCP -30 + 3 = -27 +- 1: +15 / sqrt(0.8^2 + 1^2) = +11.7; the paper's Table 1
    # low: (-9.131 + 21.52) / sqrt(0.689^2 + 1.462^2) = +7.7
    # the rows of the RAGE - POMCP table come before those of the PGS - POMCP table
    pgs_at = lines.index(next(ln for ln in lines if "PGS \u2212 POMCP |" in ln))
    diff = [ln for ln in lines[:pgs_at] if ln.startswith("| Maintenance, Low | 256 |")]
    assert len(diff) == 1, text
    cols = [c.strip() for c in diff[0].split("|")[1:-1]]
    assert cols[2:5] == ["100/100", "+15.00", "+11.7"]
    if PAPER:
        assert cols[5] == "+12.39 (+7.7 SE)"
    # PGS - POMCP likewise, where PGS ran: low at 64 sims, -20 +- 1 against -29 +- 1:
    # +9 / sqrt(2) = +6.4; the only PGS curve, so the only row
    pgs_rows = [ln for ln in lines[pgs_at:] if ln.startswith("| Maintenance")]
    assert [[c.strip() for c in ln.split("|")[1:-1]][:5] for ln in pgs_rows] == [
        ["Maintenance, Low", "64", "100/100", "+9.00", "+6.4"]]


def test_combined_se_units_by_hand():
    assert plots.combined_se_units((-12.0, 0.8), (-27.0, 1.0)) == 15.0 / (1.64 ** 0.5)
    assert plots.combined_se_units((1.0, 3.0), (0.0, 4.0)) == 0.2
    assert math.isnan(plots.combined_se_units((1.0, 0.0), (0.0, 0.0)))


def test_plot_without_paper_and_with_missing_problems(tmp_path):
    fake_cell(tmp_path, "maintenance", "medium", "pomcp", 32, -20.0)   # nothing else
    written = plots.make_all(str(tmp_path), None)
    assert [os.path.basename(p) for p in written] == ["fig1_maintenance.png", "table1.md"]
    check_png(written[0])
    text = open(written[1]).read()
    assert "Maintenance, Medium | POMCP | -20.00" in text
    assert "not available" in text


def test_plot_draws_a_users_domain_with_a_clean_name(tmp_path):
    """A sweep of one's own domain: its own figure (returns vs sims per planner), no
    empty paper figures, and a table row named after the class."""
    dom = "mydom:MachineRepair"
    for k, sims in enumerate((32, 64)):
        fake_cell(tmp_path, dom, "default", "pomcp", sims, -10.0 + k)
        fake_cell(tmp_path, dom, "default", "rage", sims, -5.0 + k, 0.5)
    fake_cell(tmp_path, "tiger", "default", "pomcp", 32, 3.0)
    written = plots.make_all(str(tmp_path), PAPER)
    assert [os.path.basename(p) for p in written] == [
        "machinerepair_default.png", "tiger_default.png", "table1.md"]
    for p in written[:2]:
        check_png(p)
    text = open(written[-1]).read()
    assert "| MachineRepair, default | POMCP | -9.00 \u00b1 1.00 (64) |" in text
    assert "| Tiger, default | POMCP |" in text
    assert "Maintenance" not in text and "Assembly" not in text and "mydom" not in text
    assert "| MachineRepair, default | 64 | 100/100 | +5.00 |" in text


def test_plot_on_a_folder_without_cells_is_one_line(tmp_path):
    (tmp_path / "cells").mkdir()
    res = airec_in_process("plot", str(tmp_path))
    assert_one_line_cli_error(res, ["no usable cells", "nothing to plot"])
    assert not os.path.exists(tmp_path / "figures")
    assert not os.path.exists(tmp_path / "table1.md")


def test_plot_from_summary_csv_only(tmp_path):
    fake_cell(tmp_path, "assembly", "default", "rage", 256, -20.0)
    sweep.write_summary_csv(str(tmp_path))
    os.remove(os.path.join(tmp_path, "cells", "assembly-default-rage-256.json"))
    recs = plots.load_results(str(tmp_path))
    assert [(r["planner"], r["sims"]) for r in recs] == [("rage", 256)]
    plots.make_all(str(tmp_path), None)
    assert "| Assembly | RAGE | -20.00" in open(os.path.join(tmp_path, "table1.md")).read()


def test_plot_cli(results, tmp_path):
    args = [sys.executable, "-m", "airec_jax.cli", "plot", str(results)]
    if PAPER:
        args += ["--paper", PAPER]
    res = subprocess.run(args, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "fig1_maintenance.png" in res.stdout and "table1.md" in res.stdout
    bad = subprocess.run([sys.executable, "-m", "airec_jax.cli", "plot",
                          str(tmp_path / "nope")], cwd=REPO, capture_output=True,
                         text=True, timeout=120)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1


@pytest.mark.skipif(PAPER is None, reason="paper_results.json not present")
def test_paper_curves_are_read():
    paper = plots.load_paper(PAPER)
    c = plots.paper_curve(paper, "maintenance", "rage", "low")
    assert c[0] == (32, -16.0, 1.105) and c[-1][0] == 131072 and len(c) == 13
    assert len(plots.paper_curve(paper, "assembly", "pomcp")) == 10
    assert plots.paper_curve(paper, "assembly", "pgs") == []
    assert json.dumps(plots.curves([]))  == "{}"


def test_random_baseline_is_drawn_as_the_floor(tmp_path, monkeypatch):
    """``--planner random`` cells: every figure of their problem draws them as its floor
    (a horizontal line at one budget, a dotted curve at several) and Table 1 lists them."""
    drawn = []
    real = plots._draw_floor

    def spy(ax, pts, colour="0.35"):
        drawn.append(list(pts))
        return real(ax, pts, colour)
    monkeypatch.setattr(plots, "_draw_floor", spy)
    dom = "mydom:MachineRepair"
    for k, sims in enumerate((32, 64)):
        fake_cell(tmp_path, dom, "default", "pomcp", sims, -10.0 + k)
    fake_cell(tmp_path, dom, "default", "random", 32, -30.0)            # one budget
    for lv in LEVELS_USED:
        fake_cell(tmp_path, "maintenance", lv, "pomcp", 64, -25.0)
        fake_cell(tmp_path, "maintenance", lv, "random", 64, -60.0)
    for sims in (256, 512):                                              # two budgets
        fake_cell(tmp_path, "assembly", "default", "rage", sims, -20.0)
        fake_cell(tmp_path, "assembly", "default", "random", sims, -70.0)
    written = plots.make_all(str(tmp_path), None)
    names = [os.path.basename(p) for p in written]
    assert names == ["fig1_maintenance.png", "fig3_assembly.png",
                     "machinerepair_default.png", "table1.md"]
    for p in written[:3]:
        check_png(p)
    # Maintenance: one floor per level in each of its two panels (POMCP, RAGE)
    drawn[:] = [d for d in drawn if d]       # a panel without random cells: none drawn
    maint = [[(64, -60.0, 1.0)]] * (2 * len(LEVELS_USED))
    assert drawn[:len(maint)] == maint
    rest = drawn[len(maint):]
    assert rest == [[(256, -70.0, 1.0), (512, -70.0, 1.0)], [(32, -30.0, 1.0)]]
    text = open(written[-1]).read()
    assert "| MachineRepair, default | POMCP |" in text and "|  | Random | -30.00" in text
    assert "| Assembly | RAGE |" in text and "|  | Random | -70.00 \u00b1 1.00 (256)" in text
    # without random cells nothing is drawn as a floor
    drawn.clear()
    other = tmp_path / "plain"
    fake_cell(other, dom, "default", "pomcp", 32, -10.0)
    plots.make_all(str(other), None)
    assert not any(drawn)


LEVELS_USED = ("low", "medium")


def test_cells_of_another_rollout_or_generator_are_their_own_series():
    base = {"domain": "rocksample", "setting": "7x8", "planner": "pomcp", "sims": 1024,
            "discounted_return_mean": 1.0, "discounted_return_se": 0.1}
    recs = [dict(base), dict(base, config={"rollout": "preferred"}),
            dict(base, config={"rollout": "uniform", "rng": "threefry13"}),
            dict(base, rollout="preferred", rng="threefry13")]      # a summary.csv row
    keys = sorted(plots.curves(recs))
    assert keys == [("rocksample", "7x8", p) for p in
                    ("pomcp", "pomcp-preferred", "pomcp-preferred-threefry13",
                     "pomcp-threefry13")]


def test_table1_best_ignores_cells_still_being_played(tmp_path):
    # A cell at fewer episodes than the others (a sweep still playing it) has a higher
    # mean: "Ours, best" is the best of the full cells; "largest" still shows the partial
    # cell with its episode count.
    for sims, mean in ((256, -20.0), (512, -18.0)):
        fake_cell(tmp_path, "maintenance", "medium", "rage", sims, mean)
    fake_cell(tmp_path, "maintenance", "medium", "rage", 1024, -10.0, episodes=32)
    plots.make_all(str(tmp_path), PAPER)
    text = open(os.path.join(tmp_path, "table1.md")).read()
    row = next(ln for ln in text.splitlines() if ln.startswith("|  | RAGE |")
               and "(512)" in ln)
    cells = [c.strip() for c in row.split("|")[1:-1]]
    assert cells[2] == "-18.00 \u00b1 1.00 (512)"
    assert cells[3] == "-10.00 \u00b1 1.00 (1024, 32 ep)"


def test_each_figure_title_counts_its_own_cells(tmp_path, monkeypatch):
    # Assembly chunks still being played (16 episodes) must not show in the title of a
    # Maintenance figure whose cells all have 100; Table 1 counts the whole folder.
    titles = {}
    for name in ("plot_maintenance", "plot_assembly"):
        real = getattr(plots, name)

        def spy(data, paper, path, meta="", _real=real):
            titles[os.path.basename(path)] = meta
            return _real(data, paper, path, meta)
        monkeypatch.setattr(plots, name, spy)
    fake_cell(tmp_path, "maintenance", "medium", "pomcp", 64, -25.0)
    fake_cell(tmp_path, "assembly", "default", "pomcp", 16384, -12.0, episodes=16)
    plots.make_all(str(tmp_path), None)
    assert titles == {"fig1_maintenance.png": "episodes 100, seed 0",
                      "fig3_assembly.png": "episodes 16, seed 0"}
    assert "episodes 16/100" in open(os.path.join(tmp_path, "table1.md")).read()


def test_differences_script_by_hand(tmp_path):
    """scripts/differences.py: every planner against POMCP at every budget both ran, in
    combined SE, with the episode counts; --sims keeps the budgets asked for."""
    mod = load_script("differences")
    fake_cell(tmp_path, "hotel", "p85", "pomcp", 64, -30.0, 1.0)
    fake_cell(tmp_path, "hotel", "p85", "pomcp", 128, -28.0, 1.0)
    fake_cell(tmp_path, "hotel", "p85", "pgs", 64, -10.0, 1.0, episodes=50)
    fake_cell(tmp_path, "hotel", "p85", "rage", 128, -40.0, 2.0)
    fake_cell(tmp_path, "hotel", "p85", "rage", 256, -40.0, 2.0)       # no POMCP there
    got = mod.rows(plots.load_results(str(tmp_path)))
    assert [r[:6] for r in got] == [("hotel", "p85", 64, "pgs", 100, 50),
                                    ("hotel", "p85", 128, "rage", 100, 100)]
    assert got[0][6:] == pytest.approx((20.0, 20.0 / 2 ** 0.5))
    assert got[1][6:] == pytest.approx((-12.0, -12.0 / 5 ** 0.5))
    assert [r[2] for r in mod.rows(plots.load_results(str(tmp_path)), {128})] == [128]
    # A variant's cells (preferred rollouts) are their own series with their own counts,
    # and do not overwrite POMCP's.
    fake_cell(tmp_path, "hotel", "p85", "pomcp", 512, -20.0, 1.0, episodes=40)
    plain = os.path.join(tmp_path, "cells", "hotel-p85-pomcp-512.json")
    rec = json.load(open(plain))
    os.rename(plain, plain.replace(".json", "-preferred.json"))
    fake_cell(tmp_path, "hotel", "p85", "pomcp", 512, -30.0, 1.0, episodes=60)
    fake_cell(tmp_path, "hotel", "p85", "pgs", 512, -10.0, 1.0)
    pref = dict(rec, rollout="preferred", config={"rollout": "preferred"})
    write_json_atomic(plain.replace(".json", "-preferred.json"), pref)
    recs = plots.load_results(str(tmp_path))
    assert plots.episode_counts(recs)[("hotel", "p85", "pomcp-preferred", 512)] == 40
    assert plots.episode_counts(recs)[("hotel", "p85", "pomcp", 512)] == 60
    at512 = [r[3:6] for r in mod.rows(recs, {512})]
    assert at512 == [("pgs", 60, 100), ("pomcp-preferred", 60, 40)]
