"""The insect hotel study pieces: configs/hotel_ecmr.toml, the authors' ECMR values
(airec_jax/data/ecmr_hotel.json) and the figure that draws them beside ours
(docs/hotel.md#the-ecmr-study). No planner runs here."""
import json
import os

from airec_jax.experiments import plots
from airec_jax.experiments.sweep_config import prepare

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def test_hotel_ecmr_config():
    cells, cfg = prepare(os.path.join(REPO, "configs", "hotel_ecmr.toml"))
    assert cfg["episodes"] == 100 and cfg["seed"] == 0
    assert len(cells) == 4 * 3 * 8
    assert {c.setting for c in cells} == {"p50", "p65", "p75", "p85"}
    assert {c.planner for c in cells} == {"pomcp", "pgs", "rage"}
    assert sorted({c.sims for c in cells}) == [32, 64, 128, 256, 512, 1024, 2048, 4096]
    assert all(dict(c.options) == {"transition_rate": 0.1} for c in cells)


def test_ecmr_data_file():
    doc = json.load(open(plots.PACKAGED_ECMR_HOTEL))
    assert doc["source"]["repository"] == "DFKI-NI/intention_recognition_ros"
    assert "src/rageplan/ECMR/DATA/hotel.R.1-16_8.out" in doc["source"]["paths"]
    assert "fTable 0" in doc["planners"]["pgs"]
    for planner in ("pomcp", "pgs"):
        for setting in ("p50", "p65", "p75", "p85"):
            pts = plots.paper_curve(doc, "hotel", planner, setting)
            assert [p[0] for p in pts] == [2 ** i for i in range(1, 17)]
    # Two values read off the files: P at perceive 0.50, 1024 sims; R at 0.85, 4096 sims.
    assert (1024, -44.31, 1.5) in plots.paper_curve(doc, "hotel", "pomcp", "p50")
    assert (4096, -9.074, 1.074) in plots.paper_curve(doc, "hotel", "pgs", "p85")


def test_hotel_figure(tmp_path):
    peer = {"cells": [{"domain": "hotel", "setting": "p85", "planner": "pgs", "sims": 1024,
                       "cpp": {"discounted_return_mean": -5.0, "discounted_return_se": 1.0},
                       "ours": {"discounted_return_mean": -6.0, "discounted_return_se": 1.2}}]}
    (tmp_path / "peer_cpp_p85.json").write_text(json.dumps(peer))
    run = {"domain": "hotel", "setting": "p85", "planner": "rage", "sims": 1024,
           "discounted_return_mean": -4.0, "discounted_return_se": 0.9}
    (tmp_path / "rage_p85_1024.json").write_text(json.dumps(run))
    (tmp_path / "other.json").write_text("[1, 2]")
    assert plots.load_peer_points(str(tmp_path)) == {
        ("hotel", "p85", "pgs", "cpp"): [(1024, -5.0, 1.0)],
        ("hotel", "p85", "pgs", "ours"): [(1024, -6.0, 1.2)],
        ("hotel", "p85", "rage", "ours"): [(1024, -4.0, 0.9)]}
    written = plots.make_all(str(tmp_path))
    fig = tmp_path / "figures" / "hotel_ecmr.png"
    assert str(fig) in written and fig.stat().st_size > 10_000


def test_plot_cli_draws_a_folder_of_peer_checks_only(tmp_path):
    """`airec plot` on a folder holding only peer_cpp / airec-run JSONs (results/hotel)."""
    import subprocess
    import sys
    run = {"domain": "hotel", "setting": "p50", "planner": "rage", "sims": 1024,
           "discounted_return_mean": -20.0, "discounted_return_se": 2.0}
    (tmp_path / "rage_p50.json").write_text(json.dumps(run))
    res = subprocess.run([sys.executable, "-m", "airec_jax.cli", "plot", str(tmp_path)],
                         capture_output=True, text=True, cwd=REPO, timeout=300)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "figures" / "hotel_ecmr.png").is_file()
    empty = tmp_path / "empty"
    empty.mkdir()
    res = subprocess.run([sys.executable, "-m", "airec_jax.cli", "plot", str(empty)],
                         capture_output=True, text=True, cwd=REPO, timeout=300)
    assert res.returncode == 2 and "no usable cells" in res.stderr
