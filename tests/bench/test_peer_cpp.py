"""scripts/peer_cpp.py and airec_jax/bench/peer_cpp.py without the authors' C++ source.

A tiny stand-in folder with the rageplan file names and the two patch anchors covers input
checks, patching, the cached build and build failures; the C++ planner's stdout format
covers the result parsing.
"""
import math
import os
import shutil
import subprocess
import sys

import pytest

from airec_jax.bench import peer_cpp as pc

SCRIPT = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))),
                      "scripts", "peer_cpp.py")
HAVE_GXX = shutil.which(os.environ.get("CXX", "g++")) is not None

WORKER_H = """#include <vector>
struct ASSEMBLY_PARAMS { std::vector<bool> needsGlue;
    void ASSEMBLY_INCORAP(){
    }
};
"""
ROBOT_CPP = """#include <vector>
struct S { int NumTypes; std::vector<int> po_truck; };
void create(S* state, int NumTypes) {
    state->NumTypes = NumTypes;
}
"""
HOTEL_CPP = """#include <vector>
struct H { int NumTypes; std::vector<int> po_objects; std::vector<double> p_empty; };
void create(H* state, int NumTypes) {
    state->NumTypes = NumTypes;
}
struct FT { void addEntry(int a, int f) {} };
void table(FT& ftable, int NumContainers, int NumTypes, int NumFeatures, int A_BRING_PARTS) {
    for(int f = 0; f < NumContainers; f++){
        ftable.addEntry(A_BRING_PARTS + f, f + NumTypes);
    }
}
"""
MCTS_CPP = """#include "mcts.h"
struct Sim { bool Step(int& s, int a, int& o, double& r) const { return s == a && o < r; } };
bool tree(Sim& Simulator, int& state, int action, int& observation, double& immediateReward) {
    bool terminal = Simulator.Step(state, action, observation, immediateReward);
    return terminal;
}
bool roll(Sim& Simulator, int& state, int action, int& observation, double& reward) {
    bool terminal;
        terminal = Simulator.Step(state, action, observation, reward);
    return terminal;
}
"""
EXPERIMENT_CPP = """struct M { int SelectAction() { return 0; } };
int search() {
    M m;
    M* mcts = &m;
        int action = mcts->SelectAction(); ///MCTS search
        return action;
}
"""
UTILS_H = """#include <stdlib.h>
inline void RandomSeed(int seed)
{
    srand(seed);
}
"""
MAIN_CPP = """#include "assembly_worker.h"
int main(int argc, char* argv[])
{
    ASSEMBLY_PARAMS p; p.ASSEMBLY_INCORAP(); return p.needsGlue.size() == 2 ? 0 : 1;
}
"""


def fake_rageplan(root, main=MAIN_CPP):
    os.makedirs(root, exist_ok=True)
    for f in pc.REQUIRED_FILES:
        with open(os.path.join(root, f), "w") as fh:
            fh.write({"assembly_worker.h": WORKER_H, "assembly_robot.cpp": ROBOT_CPP,
                      "hotel_robot.cpp": HOTEL_CPP, "mcts.cpp": MCTS_CPP, "experiment.cpp": EXPERIMENT_CPP,
                      "utils.h": UTILS_H, "main.cpp": main}.get(f, "// stand-in\n"))
    with open(os.path.join(root, "mcts.h"), "w") as fh:
        fh.write("#pragma once\n")
    return root


def run_script(*args):
    return subprocess.run([sys.executable, SCRIPT, *args], capture_output=True, text=True,
                          timeout=600)


def assert_one_line_error(res, *words):
    assert res.returncode == 2, (res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("peer_cpp: error:"), res.stderr
    for w in words:
        assert w in lines[0], lines[0]


def test_validate_source(tmp_path):
    with pytest.raises(pc.PeerError, match="does not exist"):
        pc.validate_source(str(tmp_path / "nope"))
    (tmp_path / "file").write_text("x")
    with pytest.raises(pc.PeerError, match="not a folder"):
        pc.validate_source(str(tmp_path / "file"))
    repo = tmp_path / "repo"
    fake_rageplan(str(repo / "src" / "rageplan"))
    with pytest.raises(pc.PeerError, match="not the rageplan folder.*did you mean .*src/rageplan"):
        pc.validate_source(str(repo))
    assert pc.validate_source(str(repo / "src" / "rageplan")) == str(repo / "src" / "rageplan")


def test_cells_and_sims():
    cells = pc.parse_cells(",".join(pc.DEFAULT_CELLS))
    assert [(c.domain, c.planner, c.sims, c.setting) for c in cells] == [
        ("maintenance", "pomcp", 1024, "medium"), ("maintenance", "rage", 1024, "medium"),
        ("assembly", "pomcp", 8192, "default"), ("assembly", "rage", 8192, "default")]
    assert [c.sims for c in pc.parse_cells("assembly-pgs,maintenance-pomcp", 256, "high")] == [256, 256]
    assert pc.check_sims(1024) == 10
    for bad in (0, 3, 1000):
        with pytest.raises(pc.PeerError, match="power of two"):
            pc.check_sims(bad)
    with pytest.raises(pc.PeerError, match="unknown cell 'tiger-pomcp'"):
        pc.parse_cells("tiger-pomcp")
    with pytest.raises(pc.PeerError, match="--setting"):
        pc.parse_cells("maintenance-pomcp", setting="hard")
    with pytest.raises(pc.PeerError, match="empty"):
        pc.parse_cells(" , ")


def test_hotel_cells():
    cells = pc.parse_cells("hotel-pomcp,hotel-pgs", 1024, "p50")
    assert [(c.domain, c.planner, c.sims, c.setting) for c in cells] == [
        ("hotel", "pomcp", 1024, "p50"), ("hotel", "pgs", 1024, "p50")]
    assert pc.parse_cells("hotel-rage")[0].setting == "default"
    with pytest.raises(pc.PeerError, match="--setting 'p51' is not a hotel setting; allowed: "
                                           "default, p50, p55"):
        pc.parse_cells("hotel-pomcp", setting="p51")
    with pytest.raises(pc.PeerError, match="--setting 'p50' is not a maintenance setting"):
        pc.parse_cells("maintenance-pomcp,hotel-pomcp", setting="p50")
    # ECMR/insectHotel8.prob, line for line; hotel.prob adds the entropy line.
    assert pc.problem_file(pc.Cell("hotel", "pgs", 1024, "p85")) == ("hotel", (
        "problem hotel\nexpertise 0.9\nperceive 0.85\nbringSuccess 1.0\nactivation -6\n"
        "discount 0.99\nfDiscount 0.5\nPGSAlpha 10\ntransitionRate 0.1\n"))
    assert pc.problem_file(pc.Cell("hotel", "pgs", 1024, "default"))[1].endswith(
        "perceive 0.95\nbringSuccess 1.0\nactivation -6\ndiscount 0.99\nfDiscount 0.5\n"
        "PGSAlpha 10\ntransitionRate 0.1\nentropy 0.5\n")
    rage = pc.Cell("hotel", "rage", 64, "p50")
    opt = dict(zip(*[iter(pc.cpp_args(rage, 3, "p", "o"))] * 2))
    assert (opt["--problem"], opt["--rolloutKnowledge"], opt["--fTable"]) == ("hotel", "3", "1")
    cmd = pc.ours_command(rage, 3, 0, "x.json", None, "py")
    assert cmd[cmd.index("--domain") + 1] == "hotel" and cmd[cmd.index("--setting") + 1] == "p50"
    assert cmd[cmd.index("--transition-rate") + 1] == "0.1"
    assert "--transition-rate" not in pc.ours_command(pc.Cell("assembly", "rage", 64, "default"),
                                                      3, 0, "x.json", None, "py")


def test_cpp_configuration():
    m = pc.Cell("maintenance", "rage", 1024, "low")
    args = pc.cpp_args(m, 7, "p.prob", "o.txt")
    opt = dict(zip(args[::2], args[1::2]))
    assert opt["--problem"] == "incorap_mini" and opt["--minDoubles"] == opt["--maxDoubles"] == "10"
    assert (opt["--rolloutKnowledge"], opt["--fTable"]) == ("3", "1")
    assert opt["--runs"] == "7" and opt["--numSteps"] == "100"
    assert int(opt["--timeout"]) >= 10 ** 6
    assert "expertise 0.5" in pc.problem_file(m)[1]
    a = pc.Cell("assembly", "pomcp", 8192, "default")
    opt = dict(zip(*[iter(pc.cpp_args(a, 1, "p", "o"))] * 2))
    assert (opt["--problem"], opt["--minDoubles"], opt["--rolloutKnowledge"], opt["--fTable"]) == (
        "assembly", "13", "1", "0")
    cmd = pc.ours_command(a, 4, 3, "x.json", 1, "py")
    assert cmd[:3] == ["taskset", "-c", "1"]
    assert cmd[cmd.index("--setting") + 1] == "default" and cmd[cmd.index("--seed") + 1] == "3"


def test_patches(tmp_path):
    src = fake_rageplan(str(tmp_path / "rp"))
    assert pc.apply_patches(src) == ["glue", "q27", "hotel_reset", "hotel_ftable", "seed",
                                     "seed_main", "steps", "steps_tree", "steps_rollout",
                                     "steps_search"]
    assert "if (f + NumTypes < NumFeatures)" in open(os.path.join(src, "hotel_robot.cpp")).read()
    assert ("state->po_objects.clear(); state->p_empty.clear();"
            in open(os.path.join(src, "hotel_robot.cpp")).read())
    assert "needsGlue = {true, true};" in open(os.path.join(src, "assembly_worker.h")).read()
    assert "state->po_truck.clear();" in open(os.path.join(src, "assembly_robot.cpp")).read()
    mcts = open(os.path.join(src, "mcts.cpp")).read()
    assert mcts.count("++airec_tree_steps;") == 1 and mcts.count("++airec_rollout_steps;") == 1
    assert "airec_sim_steps tree=%lld rollout=%lld" in mcts
    src2 = fake_rageplan(str(tmp_path / "rp2"))
    with open(os.path.join(src2, "assembly_robot.cpp"), "w") as fh:
        fh.write("// rewritten upstream\n")
    with pytest.raises(pc.PeerError, match="patch q27: expected text .* not found in assembly_robot.cpp"):
        pc.apply_patches(src2)
    with open(os.path.join(src2, "assembly_worker.h"), "w") as fh:
        fh.write(WORKER_H + WORKER_H)
    with pytest.raises(pc.PeerError, match="patch glue: .* found 2 times"):
        pc.apply_patches(src2)


CPP_STDOUT = """Running INCORAP MWE - Expert lvl. 0.750000
Main runs
Starting run 1 with 256 simulations... 
Terminal state reached.
Discounted return = -37.0862, average = -37.0862
Undiscounted return = -41, average = -41
Starting run 2 with 256 simulations... 
Maximum number of steps reached (100)
Discounted return = -28.2034, average = -32.6448
Undiscounted return = -28, average = -34.5
Starting run 3 with 256 simulations... 
Terminal state reached.
Discounted return = -20.9125, average = -28.734
Undiscounted return = -22, average = -30.3333
Simulations = 256
Runs = 3
Undiscounted return = -30.3333 +- 4.57853
Discounted return = -28.734 +- 3.81834
Time = 0.0178323
"""


def test_parse_cpp_output():
    out = pc.parse_cpp_output(CPP_STDOUT, episodes=3)
    assert out["episode_returns"] == [-37.0862, -28.2034, -20.9125]
    assert out["episode_undiscounted_returns"] == [-41, -28, -22]
    assert out["terminated"] == 2
    assert math.isclose(out["discounted_return_mean"], -28.734, abs_tol=1e-3)
    assert math.isclose(out["discounted_return_se"], 3.81834, rel_tol=1e-4)   # population SE
    assert math.isclose(out["undiscounted_return_se"], 4.57853, rel_tol=1e-4)
    with pytest.raises(pc.PeerError, match="ran 3 of 100 episodes"):
        pc.parse_cpp_output(CPP_STDOUT, episodes=100)
    with pytest.raises(pc.PeerError, match="could not parse"):
        pc.parse_cpp_output("Segmentation fault\n")
    with pytest.raises(pc.PeerError, match="Runs = 4"):
        pc.parse_cpp_output(CPP_STDOUT.replace("Runs = 3", "Runs = 4"))
    with pytest.raises(pc.PeerError, match="disagrees"):
        pc.parse_cpp_output(CPP_STDOUT.replace("-28.734 +- 3.81834", "-10 +- 3.8"))


@pytest.mark.skipif(not HAVE_GXX, reason="needs g++")
def test_step_count_patch_compiles_and_reports(tmp_path):
    """The patched counters run in a real program: two tree steps, one rollout step and three searches counted,
    reported on stderr at exit, parsed back."""
    src = fake_rageplan(str(tmp_path / "rp"))
    pc.apply_patches(src)
    with open(os.path.join(src, "main.cpp"), "w") as fh:
        fh.write('struct Sim { bool Step(int& s, int a, int& o, double& r) const; };\n'
                 'bool Sim::Step(int& s, int a, int& o, double& r) const { return false; }\n'
                 'bool tree(Sim&, int&, int, int&, double&);\n'
                 'bool roll(Sim&, int&, int, int&, double&);\n'
                 'int search();\n'
                 'int main() { Sim m; int s = 0, o = 0; double r = 0;\n'
                 '  tree(m, s, 0, o, r); tree(m, s, 0, o, r); roll(m, s, 0, o, r);\n'
                 '  search(); search(); search(); }\n')
    exe = str(tmp_path / "a.out")
    cpp = [os.path.join(src, f) for f in ("main.cpp", "mcts.cpp", "experiment.cpp")]
    subprocess.run([os.environ.get("CXX", "g++"), "-O1", "-o", exe, *cpp], check=True)
    res = subprocess.run([exe], capture_output=True, text=True, timeout=60)
    assert pc.parse_step_counts(res.stderr) == {"tree_steps": 2, "rollout_steps": 1,
                                                "searches": 3}
    assert pc.parse_step_counts("no such line\n") == {}


def test_script_bad_input(tmp_path):
    assert_one_line_error(run_script(str(tmp_path / "missing")), "does not exist")
    repo = tmp_path / "repo"
    fake_rageplan(str(repo / "src" / "rageplan"))
    assert_one_line_error(run_script(str(repo)), "not the rageplan folder", "did you mean")
    src = str(repo / "src" / "rageplan")
    assert_one_line_error(run_script(src, "--sims", "1000"), "power of two")
    assert_one_line_error(run_script(src, "--cells", "maintenance-dqn"), "unknown cell")
    assert_one_line_error(run_script(src, "--episodes", "0"), "positive integer")
    assert_one_line_error(run_script(src, "--our-core", "4096"), "core 4096 does not exist")
    assert_one_line_error(run_script(src, "--without-patch", "glue"),
                          "--without-patch: glue cannot be left out", "allowed: q27, hotel_reset")


def test_without_patch_leaves_the_model_patch_out(tmp_path):
    # --without-patch q27: the published CreateStartState (the leak) in its own cached
    # build; every other patch still applied; a name that is not optional is refused.
    assert [p.name for p in pc.patches_without(["q27"])] == [
        p.name for p in pc.PATCHES if p.name != "q27"]
    src = fake_rageplan(str(tmp_path / "rp"))
    assert "q27" not in pc.apply_patches(src, pc.patches_without(["q27"]))
    assert "state->po_truck.clear();" not in open(os.path.join(src, "assembly_robot.cpp")).read()
    assert "needsGlue = {true, true};" in open(os.path.join(src, "assembly_worker.h")).read()
    clean = fake_rageplan(str(tmp_path / "clean"))
    assert pc.source_hash(clean) != pc.source_hash(clean, ["q27"])
    assert pc.source_hash(clean, ["q27", "hotel_reset"]) == pc.source_hash(clean, ["hotel_reset", "q27"])
    with pytest.raises(pc.PeerError, match="steps cannot be left out"):
        pc.patches_without(["steps"])


@pytest.mark.skipif(not HAVE_GXX, reason="no C++ compiler")
def test_script_build_cached_and_failure(tmp_path):
    cache = str(tmp_path / "cache")
    src = fake_rageplan(str(tmp_path / "rp"))
    res = run_script(src, "--build-only", "--cache-dir", cache)
    assert res.returncode == 0, res.stderr
    assert "built in" in res.stdout and "patches glue, q27" in res.stdout
    (key,) = os.listdir(cache)
    exe = os.path.join(cache, key, pc.EXE_NAME)
    assert subprocess.run([exe]).returncode == 0          # the glue patch took effect
    assert open(os.path.join(src, "assembly_worker.h")).read() == WORKER_H   # source untouched
    res = run_script(src, "--build-only", "--cache-dir", cache)
    assert res.returncode == 0 and "cached build" in res.stdout, res.stderr
    broken = fake_rageplan(str(tmp_path / "broken"),
                           main="int main(int argc, char* argv[])\n{\n    return x y;\n")
    assert_one_line_error(run_script(broken, "--build-only", "--cache-dir", cache),
                          "build failed", "build.log")


def test_run_cpp_reports_the_child_cpu_time(tmp_path):
    """run_cpp's cpu_seconds is the child's own CPU time: a stand-in planner that burns
    about 0.3 s of CPU and then sleeps 0.3 s reports its output, a wall time covering
    both and a CPU time covering the burn but not the sleep."""
    exe = tmp_path / "fake_planner"
    out = tmp_path / "stdout.txt"
    out.write_text(CPP_STDOUT)
    exe.write_text(f"#!{sys.executable}\nimport time\n"
                   "t = time.process_time()\n"
                   "while time.process_time() - t < 0.3: pass\n"
                   "time.sleep(0.3)\n"
                   f"print(open({str(out)!r}).read(), end='')\n")
    exe.chmod(0o755)
    cell = pc.parse_cells("maintenance-pomcp", sims=1024, setting="medium")[0]
    res = pc.run_cpp(str(exe), cell, 3, str(tmp_path / "work"), None)
    assert res["episode_returns"] == [-37.0862, -28.2034, -20.9125]
    assert res["wall_seconds"] >= 0.6
    assert 0.25 <= res["cpu_seconds"] <= res["wall_seconds"] - 0.2


# ---- chunked C++ runs (--cpp-chunk-episodes) ---------------------------------------------
SEED_MAIN = """#include <cstdio>
#include "utils.h"
int main(int argc, char* argv[])
{
    int a = rand();
    if (argc > 1) RandomSeed(0);   // as a constructor that seeds does
    std::printf("%d %d\\n", a, rand());
    return 0;
}
"""
REF_MAIN = """#include <cstdio>
#include <cstdlib>
int main(int argc, char* argv[])
{
    srand(atoi(argv[1])); int a = rand();
    srand(atoi(argv[2])); std::printf("%d %d\\n", a, rand());
    return 0;
}
"""


@pytest.mark.skipif(not HAVE_GXX, reason="needs g++")
def test_seed_patches_offset_both_streams_by_the_environment(tmp_path):
    """With AIREC_CPP_SEED = c, rand()'s default stream (srand(1)'s, where a problem never
    seeds) becomes srand(1 + 65536 c)'s and RandomSeed(s) seeds srand(s + 65536 c); unset
    or 0 is the published program; chunk 1 of a seed-0 problem is not its chunk 0 (glibc
    takes srand(0) for srand(1))."""
    src = fake_rageplan(str(tmp_path / "rp"), main=SEED_MAIN)
    pc.apply_patches(src)
    gxx = os.environ.get("CXX", "g++")
    exe, ref = tmp_path / "seed", tmp_path / "ref"
    subprocess.run([gxx, "-I", src, os.path.join(src, "main.cpp"), "-o", str(exe)],
                   check=True, capture_output=True)
    (tmp_path / "ref.cpp").write_text(REF_MAIN)
    subprocess.run([gxx, str(tmp_path / "ref.cpp"), "-o", str(ref)], check=True,
                   capture_output=True)
    base = {k: v for k, v in os.environ.items() if k != "AIREC_CPP_SEED"}

    def run(exe, *args, seed=None):
        env = base if seed is None else dict(base, AIREC_CPP_SEED=seed)
        return subprocess.run([str(exe), *args], capture_output=True, text=True, check=True,
                              env=env).stdout.split()

    # default stream, then RandomSeed(0)
    assert run(exe, "x") == run(exe, "x", seed="0") == run(ref, "1", "0")
    assert run(exe, "x", seed="3") == run(ref, str(1 + 3 * 65536), str(3 * 65536))
    # a problem that never seeds: the default stream alone
    assert run(exe)[0] == run(ref, "1", "1")[0]
    assert run(exe, seed="3")[0] == run(ref, str(1 + 3 * 65536), "1")[0]
    # chunks 0 and 1 of a problem that seeds 0 differ
    assert run(exe, "x")[1] != run(exe, "x", seed="1")[1]
    assert run(exe, "x")[0] != run(exe, "x", seed="1")[0]


FAKE_CHUNK_PLANNER = """#!{python}
import os, sys
seed = int(os.environ.get("AIREC_CPP_SEED", "0"))
runs = int(sys.argv[sys.argv.index("--runs") + 1])
with open({log!r}, "a") as fh:
    fh.write(f"{{seed}} {{runs}}\\n")
if str(seed) == os.environ.get("FAKE_FAIL_SEED"):
    sys.exit(1)
rets = [100.0 * seed + i for i in range(runs)]
for i, r in enumerate(rets):
    print(f"Discounted return = {{r}}, average = {{sum(rets[:i + 1]) / (i + 1)}}")
    print(f"Undiscounted return = {{r + 1}}, average = 0")
print(f"Runs = {{runs}}")
"""


def _chunk_planner(tmp_path):
    exe, log = tmp_path / "fake_planner", tmp_path / "calls.txt"
    exe.write_text(FAKE_CHUNK_PLANNER.format(python=sys.executable, log=str(log)))
    exe.chmod(0o755)
    return str(exe), log


def test_chunked_run_resumes_after_a_stop(tmp_path, monkeypatch):
    """25 episodes in chunks of 10: chunk c is one process seeded c with its own episode
    count; a run stopped in chunk 2 has saved chunks 0 and 1, and the rerun from them
    plays chunk 2 only; the merged record joins the episodes in chunk order."""
    exe, log = _chunk_planner(tmp_path)
    cell = pc.parse_cells("rocksample-pgs", sims=1024)[0]
    saved = []
    monkeypatch.setenv("FAKE_FAIL_SEED", "2")
    with pytest.raises(pc.PeerError, match="failed on rocksample"):
        pc.run_cpp_chunks(exe, cell, 25, 10, str(tmp_path / "w"), None, [], saved.append)
    assert [[c["cpp_seed"] for c in s] for s in saved] == [[0], [0, 1]]
    monkeypatch.delenv("FAKE_FAIL_SEED")
    chunks = pc.run_cpp_chunks(exe, cell, 25, 10, str(tmp_path / "w2"), None, saved[-1],
                               saved.append)
    assert log.read_text().split("\n")[:-1] == ["0 10", "1 10", "2 5", "2 5"]
    assert [c["episodes"] for c in chunks] == [10, 10, 5]
    merged = pc.merge_chunks(chunks)
    want = [float(i) for i in range(10)] + [100.0 + i for i in range(10)] + [
        200.0 + i for i in range(5)]
    assert merged["episode_returns"] == want
    assert merged["episode_undiscounted_returns"] == [r + 1 for r in want]
    from airec_jax.stats import mean_se
    assert (merged["discounted_return_mean"], merged["discounted_return_se"]) == mean_se(want)
    assert merged["wall_seconds"] == pytest.approx(sum(c["wall_seconds"] for c in chunks))
    # A finished run reruns nothing.
    again = pc.run_cpp_chunks(exe, cell, 25, 10, str(tmp_path / "w3"), None, chunks,
                              saved.append)
    assert again == chunks and len(log.read_text().split("\n")) == 5


def test_chunked_run_refusals(tmp_path):
    exe, _ = _chunk_planner(tmp_path)
    cell = pc.parse_cells("rocksample-pgs", sims=1024)[0]
    one = pc.run_cpp_chunks(exe, cell, 10, 10, str(tmp_path / "a"), None, [], lambda c: None)
    with pytest.raises(pc.PeerError, match="not the first chunks of 20 episodes in chunks of 5"):
        pc.run_cpp_chunks(exe, cell, 20, 5, str(tmp_path / "b"), None, one, lambda c: None)
    with pytest.raises(pc.PeerError, match="lack their 'episodes' or 'cpp_seed'"):
        pc.run_cpp_chunks(exe, cell, 20, 10, str(tmp_path / "c"), None, [{"x": 1}],
                          lambda c: None)


def test_stopped_chunks_reads_only_its_own_run(tmp_path):
    import json
    path = tmp_path / "run.json"
    assert pc.stopped_chunks(str(path), "h1", 100, 10) == {}
    doc = {"peer": {"source_hash": "h1"}, "episodes": 100, "cpp_chunk_episodes": 10,
           "cells": [{"cell": "rocksample-7x8-pgs-1024", "cpp": {"chunks": [{"x": 1}]}}]}
    path.write_text(json.dumps(doc))
    assert pc.stopped_chunks(str(path), "h1", 100, 10) == {
        "rocksample-7x8-pgs-1024": doc["cells"][0]}
    for args in (("h2", 100, 10), ("h1", 50, 10), ("h1", 100, 5)):
        with pytest.raises(pc.PeerError, match="holds another run.*remove it"):
            pc.stopped_chunks(str(path), *args)
    path.write_text(json.dumps({"cells": []}))
    with pytest.raises(pc.PeerError, match="not a chunked run's file"):
        pc.stopped_chunks(str(path), "h1", 100, 10)


def test_script_chunk_option_needs_cpp_only_json_and_one_repeat(tmp_path):
    src = fake_rageplan(str(tmp_path / "rp"))
    for extra, what in (([], "--cpp-only"), (["--cpp-only"], "--json"),
                        (["--cpp-only", "--json", "x.json"], "--repeats 1")):
        assert_one_line_error(run_script(src, "--cells", "rocksample-pgs",
                                         "--cpp-chunk-episodes", "10", *extra),
                              "--cpp-chunk-episodes needs", what)


def test_cpp_only_records_of_repeats_and_of_chunks():
    """scripts/peer_cpp.py --cpp-only writes one record per cell, from its repeats (the
    fastest wall time, the first run's returns) or, chunked, from the merged chunks (the
    episodes played so far beside the requested count, and the chunks kept): every field."""
    import argparse
    import importlib.util
    spec = importlib.util.spec_from_file_location("peer_cpp_script", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    cell = pc.parse_cells("rocksample-pgs", sims=1024)[0]
    args = argparse.Namespace(episodes=4)

    def run(wall, returns):
        from airec_jax.stats import mean_se
        m, se = mean_se(returns)
        return {"wall_seconds": wall, "cpu_seconds": wall - 0.5, "episodes": len(returns),
                "discounted_return_mean": m, "discounted_return_se": se,
                "undiscounted_return_mean": m + 1, "undiscounted_return_se": se,
                "terminated": len(returns), "episode_returns": returns,
                "episode_undiscounted_returns": [r + 1 for r in returns],
                "command": ["rageplan", str(wall)]}
    head = {"cell": cell.name, "domain": "rocksample", "setting": cell.setting,
            "planner": "pgs", "rollout": "uniform", "sims": 1024}
    runs = [run(3.0, [1.0, 2.0, 3.0, 4.0]), run(2.0, [1.0, 2.0, 3.0, 4.0])]
    assert mod._cpp_only_result(cell, args, runs) == dict(
        head, episodes=4, cpp_wall_seconds=2.0, cpp=mod._cpp_row(cell, runs))
    assert mod._cpp_row(cell, runs)["wall_seconds"] == [3.0, 2.0]
    chunks = [run(5.0, [1.0, 2.0])]                 # 2 of the 4 requested episodes
    merged = pc.merge_chunks(chunks)
    rec = mod._cpp_only_result(cell, args, [merged], chunks)
    assert rec == dict(head, episodes=2, requested_episodes=4, cpp_wall_seconds=5.0,
                       cpp=mod._cpp_row(cell, [merged], chunks))
    assert rec["cpp"]["chunks"] == chunks and rec["cpp"]["episode_returns"] == [1.0, 2.0]
