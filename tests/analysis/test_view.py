"""airec view: a synthetic traced run drawn to PNG + self-contained HTML; bad input."""
import argparse
import base64
import json
import os
import shutil
import subprocess

import pytest

from airec_jax.analysis import view

NAMES = ("perceive", "bring screwdriver", "bring multimeter", "bring part",
         "bring hammer", "bring drill", "bring pliers")


def synthetic_episode(n=24):
    ep = _episode24()
    if n == 24:
        return ep
    cut = {k: (v[:n] if isinstance(v, list) else v) for k, v in ep.items()}
    cut["intentions"] = {name: dict(e, posterior=e["posterior"][:n], truth=e["truth"][:n])
                         for name, e in ep["intentions"].items()}
    return dict(cut, steps=n)


def _episode24():
    n = 24
    """A Maintenance-like episode: the board is broken; the worker inspects the board
    (needs the multimeter from step 3), the robot perceives, grows sure, brings it at
    step 6; then the worker needs the part (step 9), which the robot brings at step 12."""
    act = [0, 1, 1, 1, 1, 1, 1, 1, 3, 3, 3, 3, 3, 1, 1, 0, 1, 1, 2, 1, 0, 4, 4, 4]
    actions = [0] * n
    actions[6], actions[12] = 2, 3
    rewards = [-0.5] * n
    rewards[6], rewards[12], rewards[-1] = -5.0, -3.0, 9.5
    tool_truth = [-1, -1, -1, 1, 1, 1, 1, -1, -1, 2, 2, 2, 2] + [-1] * (n - 13)
    tool_post, fault_post = [], []
    for t in range(n):
        pm = min(1.0, max(0.0, (t - 1) * 0.3)) if t < 7 else 0.0
        pp = min(1.0, max(0.0, (t - 8) * 0.35)) if 8 <= t < 13 else 0.0
        none = max(0.0, 1.0 - pm - pp)
        tool_post.append([0.0, round(pm, 3), round(pp, 3), round(none, 3)])
        b = min(0.95, 0.25 + 0.1 * t) if t < 13 else 0.02
        fault_post.append([round(1 - b, 3), round(b, 3), 0.0, 0.0])
    return {
        "steps": n, "actions": actions, "action_names": [NAMES[a] for a in actions],
        "observations": [2] * n, "rewards": rewards, "activity": act,
        "root_visits": [[10] * 7] * n, "q_values": [[None] * 7] * n,
        "belief_size": [1024 - 30 * t for t in range(n)],
        "reinvigorated": [t % 5 == 4 for t in range(n)],
        "intentions": {
            "faulty": {"labels": ["neither", "board", "compartment", "both"],
                       "posterior": fault_post,
                       "truth": [1] * 13 + [0] * (n - 13)},
            "tool": {"labels": ["screwdriver", "multimeter", "part", "none"],
                     "posterior": tool_post, "truth": tool_truth, "need": True},
        },
    }


def write_run(path, traces):
    with open(path, "w") as fh:
        json.dump({"domain": "maintenance", "setting": "medium", "planner": "rage",
                   "sims": 1024, "traces": traces}, fh)


def args_for(run, episode=None, out=None):
    p = argparse.ArgumentParser()
    view.add_view_parser(p.add_subparsers(dest="command"))
    argv = ["view", str(run)] + (["--episode", str(episode)] if episode is not None else [])
    return p.parse_args(argv + (["--out", str(out)] if out else []))


def test_render_png_and_self_contained_html(tmp_path):
    paths = view.render(synthetic_episode(), "maintenance", str(tmp_path / "ep0"),
                        {"planner": "rage", "sims": 1024, "episode": 0})
    png, page = paths
    assert png.endswith(".png") and page.endswith(".html")
    data = open(png, "rb").read()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    text = open(page, encoding="utf-8").read()
    assert base64.b64encode(data).decode() in text          # the PNG itself, inline
    for needle in ("bring multimeter", "tool", "faulty", "lead time", "<table"):
        assert needle in text
    for external in ("http://", "https://", "<script src", "<link "):
        assert external not in text
    # Metrics table: the multimeter need (t=3) is known at t=4, the part (t=9) at t=11:
    # both recognised, leads -1 and -2.
    assert "2/2" in text and "-1.5" in text


def test_main_view_all_episodes_and_one(tmp_path, capsys):
    run = tmp_path / "run.json"
    write_run(run, [synthetic_episode(8), synthetic_episode(5)])
    assert view.main_view(args_for(run)) == 0
    out = capsys.readouterr().out.split()
    assert [os.path.basename(p) for p in out] == [
        "run_ep0.png", "run_ep0.html", "run_ep1.png", "run_ep1.html"]
    assert view.main_view(args_for(run, episode=1, out=tmp_path / "fig.png")) == 0
    assert capsys.readouterr().out.split() == [str(tmp_path / "fig.png"),
                                               str(tmp_path / "fig.html")]


def test_old_padded_traces_are_read(tmp_path):
    run = tmp_path / "old.json"
    with open(run, "w") as fh:
        json.dump({"domain": "tiger", "traces": {
            "actions": [[0, 0, 1, -1], [0, 2, -1, -1]], "observations": [[0, 0, 0, -1]] * 2,
            "rewards": [[-1, -1, 10, 0], [-1, 10, 0, 0]], "activity": [[-1] * 4] * 2}}, fh)
    loaded = view.load_run(str(run))["traces"]
    assert [t["steps"] for t in loaded] == [3, 2] and loaded[1]["rewards"] == [-1, 10]
    assert view.main_view(args_for(run, episode=0, out=tmp_path / "t")) == 0


@pytest.mark.parametrize("content, episode, needle", [
    (None, None, "no such file"),
    ("{not json", None, "is not JSON"),
    (json.dumps({"domain": "x"}), None, "has no traces"),
    (json.dumps({"domain": "x", "traces": []}), None, "has no traces"),
    ("TRACE", 5, "--episode 5 is out of range"),
    ("TRACE", -1, "out of range"),
])
def test_bad_input_one_line_exit_2(tmp_path, capsys, content, episode, needle):
    run = tmp_path / "bad.json"
    if content == "TRACE":
        write_run(run, [synthetic_episode(6)])
    elif content is not None:
        run.write_text(content)
    with pytest.raises(SystemExit) as e:
        view.main_view(args_for(run, episode=episode))
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("airec: error: ") and needle in err and err.count("\n") == 1


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.mark.skipif(CHROMIUM is None, reason="no headless chromium here")
def test_html_opens_in_headless_chromium(tmp_path):
    _, page = view.render(synthetic_episode(10), "maintenance", str(tmp_path / "ep"))
    shot = tmp_path / "shot.png"
    subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu",
                    f"--screenshot={shot}", "--window-size=1400,1800",
                    "file://" + page], check=True, timeout=60,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    assert shot.exists() and shot.stat().st_size > 10_000
