"""Peer benchmark helpers: the authors' C++ planner (``rageplan``) against ours.

Used by ``scripts/peer_cpp.py``. The C++ source is *never* part of this repository: the
user gives a local copy of the published folder ``src/rageplan`` of
DFKI-NI/intention_recognition_ros; we copy it into a cache folder outside the repository,
patch the copy there, and build it with ``g++`` (the folder has no ROS dependency of its
own; only the repository's catkin ``CMakeLists.txt`` does, so we bypass it).

How the C++ planner is driven (facts read off its ``main.cpp`` / ``Parser.h`` /
``experiment.cpp``):

* ``--problem incorap_mini`` is Maintenance, ``--problem assembly`` is Assembly (the
  7-container layout, our ``--setting default``), ``--problem rocksample --size 7
  --number 8`` is RockSample(7,8) (our ``--setting 7x8``; ``11x11`` likewise; it reads no
  input file), ``--problem hotel`` is the insect hotel
  (docs/hotel.md); ``--inputFile`` holds ``key value`` lines (Maintenance: ``expertise``;
  Assembly's expertise is unused; the hotel: the full problem file, the authors'
  ``hotel.prob`` for ``default`` and ``ECMR/insectHotel<i>.prob`` for ``p50`` .. ``p95``,
  written out value by value by :func:`problem_file`). Ours runs the same hotel setting
  with ``--transition-rate 0.1``, the files' ``transitionRate``.
* simulations = particles = ``2 ** minDoubles`` (``minDoubles == maxDoubles``), so budgets
  must be powers of two; transforms = sims / 16 (its ``TransformDoubles = -4``).
* planner: ``--rolloutKnowledge 1 --fTable 0`` is POMCP, ``3 0`` is the PGS planner
  (shaping + PGS rollouts), ``3 1`` is RAGE (PGS + IRE), as in
  docs/models.md#search-and-statistics. ``--rollout preferred`` (POMCP only) is
  ``--rolloutKnowledge 2``: ``SelectRandom`` draws uniformly from the domain's
  ``GeneratePreferred`` (RockSample: Silver and Veness's preferred actions,
  docs/models.md#rocksample-preferred-actions; the other domains: their legal actions).
  RAGE on RockSample (``3 1``) stops with a floating point exception in the first real
  step: RockSample defines no F-table, and ``MCTS::beliefRevision`` then draws
  ``Random(0)`` (``rand() % 0``) to switch a feature back on.
* ``--runs`` episodes of at most ``--numSteps 100`` steps; ``--timeout`` seconds caps the
  whole run (we pass a large value so no episode is cut).
* the seed is fixed: every problem constructor calls ``RandomSeed(0)``; one stream for all
  episodes (docs/models.md#search-and-statistics). Ours gets ``--seed``; the two streams
  differ anyway.
* it prints ``Discounted return = X, average = Y`` and ``Undiscounted return = ...`` per
  episode and ``Discounted return = M +- SE`` (population variance,
  docs/models.md#search-and-statistics) at the end; we parse the per-episode lines.

Patches (small exact text substitutions on the cached copy; a missing anchor is an error):

* ``glue``: ``ASSEMBLY_PARAMS::ASSEMBLY_INCORAP()`` never fills the per-truck
  ``needsGlue`` vector that ``createStartState`` indexes, so Assembly reads past an empty
  vector; set both trucks' flags to true (the layout the model runs,
  docs/models.md#assembly-layouts).
* ``q27``: ``ASSEMBLY_ROBOT::CreateStartState`` appends fresh truck-type records to a
  pooled state without clearing the old ones
  (docs/models.md#assembly-differences-and-quirks); clear them first, so every episode
  starts from P0 = 0.5 like ours.
* ``hotel_reset``: ``HOTEL_ROBOT::CreateStartState`` has the same leak: it appends the
  hotel-type record and the five P(empty) values to a pooled state without clearing the
  old ones, and then reads the old ones (docs/hotel.md#differences-and-quirks); clear
  both first, so every episode and every initial particle starts from P(A) = 0.5 and
  P(empty) = 0.5 like ours.
* ``hotel_ftable``: ``HOTEL_ROBOT::initializeFTable`` adds entries for bring black and bring
  yellow under features 5 and 6 of a five-feature table; the feature revision then writes
  past its array of five and ``--fTable 1`` aborts (heap corruption) in the first search.
  Drop those two entries, which the revision never reads: bring black and yellow are always
  allowed, as in our model (docs/hotel.md#ire). POMCP and PGS do not use the table.
* ``seed`` and ``seed_main``: a stream offset c from the environment (``AIREC_CPP_SEED``;
  unset or 0: the published stream). Most problems seed in their constructor
  (``RandomSeed(0)``: Maintenance's ``incorap_mini``, Assembly, the hotel); RockSample's
  fixed layouts never do (``Init_7_8`` and ``Init_11_11`` skip the ``RandomSeed(0)`` of
  ``InitGeneral``) and run on ``rand()``'s default stream, which is ``srand(1)``'s. So
  ``RandomSeed(seed)`` (``utils.h``) seeds ``srand(seed + 65536 c)`` and ``main`` starts
  with ``srand(1 + 65536 c)`` when the variable is set (not ``seed + c``: glibc's
  ``srand`` takes 0 for 1, so chunk 1 would replay a seed-0 problem's stream). A run in
  chunks (``scripts/peer_cpp.py --cpp-chunk-episodes``) plays chunk c as its own process
  with ``AIREC_CPP_SEED=c``: chunk 0 is the first episodes of the one-stream run, the
  others are streams of their own.
* ``steps``: count the simulated steps (``MCTS::SimulateQ``'s tree steps and
  ``MCTS::Rollout``'s rollout steps; not the real steps nor the belief updates) and the
  searches (``SelectAction`` calls of ``experiment.cpp``: one per real step), and print
  ``airec_sim_steps tree=T rollout=R searches=K`` on stderr at exit, for the cost model's
  nanoseconds per simulated step and time per real step (``scripts/step_cost.py``). An
  integer increment per step: no measurable time.
"""
from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import re
import shutil
import subprocess

from airec_jax.options import RNGS, variant_suffix

# Files of the rageplan folder that identify it and that the build needs.
REQUIRED_FILES = ("main.cpp", "mcts.cpp", "experiment.cpp", "Parser.h", "incorap_mini.cpp",
                  "maintenance_worker.cpp", "assembly_robot.cpp", "assembly_worker.h",
                  "hotel_robot.cpp", "utils.h")
PATCH_VERSION = "8"          # bump when PATCHES change, so old cached builds are not reused
CXXFLAGS = ("-O3", "-std=c++11")   # the authors' CMakeLists: -O3, C++11
EXE_NAME = "rageplan"
CPP_TIMEOUT_ARG = 10_000_000   # seconds: never truncate a run (its default is 1000)

MAINTENANCE_EXPERTISE = {"low": 0.5, "medium": 0.75, "high": 0.9}
PLANNER_KNOWLEDGE = {"pomcp": (1, 0), "pgs": (3, 0), "rage": (3, 1)}   # rolloutKnowledge, fTable
ROLLOUTS = ("uniform", "preferred")      # our --rollout; preferred = rolloutKnowledge 2
PREFERRED_KNOWLEDGE = 2
DEFAULT_SIMS = {"maintenance": 1024, "assembly": 8192, "hotel": 1024, "rocksample": 1024}
# The hotel's problem files (docs/hotel.md#settings): hotel.prob, ECMR/insectHotel1..10.prob.
HOTEL_ACCURACY = {"default": 0.95, **{f"p{round(100 * a)}": a for a in
                                      (0.5, 0.55, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.9, 0.95)}}
HOTEL_TRANSITION_RATE = 0.1
ROCKSAMPLE_SIZES = {"7x8": (7, 8), "11x11": (11, 11)}     # setting -> (--size, --number)
DEFAULT_SETTING = {"maintenance": "medium", "assembly": "default", "hotel": "default",
                   "rocksample": "7x8"}
SETTINGS = {"maintenance": tuple(MAINTENANCE_EXPERTISE), "assembly": ("default",),
            "hotel": tuple(HOTEL_ACCURACY), "rocksample": tuple(ROCKSAMPLE_SIZES)}
DEFAULT_CELLS = ("maintenance-pomcp", "maintenance-rage", "assembly-pomcp", "assembly-rage")


class PeerError(Exception):
    """Bad input or a failed build/run: the script prints one line and exits 2."""


@dataclasses.dataclass(frozen=True)
class Patch:
    name: str
    path: str          # relative to the rageplan folder
    old: str           # must occur exactly once
    new: str
    why: str


PATCHES = (
    Patch("glue", "assembly_worker.h", "void ASSEMBLY_INCORAP(){",
          "void ASSEMBLY_INCORAP(){\n\t\tneedsGlue = {true, true}; // airec_jax peer patch: "
          "both trucks need glue",
          "ASSEMBLY_INCORAP() leaves needsGlue empty, createStartState indexes it per truck"),
    Patch("q27", "assembly_robot.cpp", "state->NumTypes = NumTypes;",
          "state->NumTypes = NumTypes;\n    state->po_truck.clear(); // airec_jax peer patch: "
          "docs/models.md#assembly-differences-and-quirks",
          "pooled start states keep the previous episode's truck-type records "
          "(docs/models.md#assembly-differences-and-quirks)"),
    Patch("hotel_reset", "hotel_robot.cpp", "state->NumTypes = NumTypes;",
          "state->NumTypes = NumTypes;\n    state->po_objects.clear(); state->p_empty.clear(); "
          "// airec_jax peer patch: docs/hotel.md#differences-and-quirks",
          "pooled start states keep (and read) the previous state's hotel-type record and "
          "P(empty) values (docs/hotel.md#differences-and-quirks)"),
    Patch("hotel_ftable", "hotel_robot.cpp",
          "        ftable.addEntry(A_BRING_PARTS + f, f + NumTypes);",
          "        if (f + NumTypes < NumFeatures) // airec_jax peer patch: docs/hotel.md#ire\n"
          "            ftable.addEntry(A_BRING_PARTS + f, f + NumTypes);",
          "bring black/yellow name features past the table; the revision writes out of "
          "bounds and RAGE aborts (docs/hotel.md#ire)"),
    Patch("seed", "utils.h", "    srand(seed);\n",
          "    // airec_jax peer patch: a chunked run adds AIREC_CPP_SEED (unset: the seed)\n"
          '    const char* airec_seed = getenv("AIREC_CPP_SEED");\n'
          "    srand(seed + (airec_seed ? 65536u * atoi(airec_seed) : 0u));\n",
          "chunked runs: chunk c seeds its stream c past the problem's fixed seed"),
    Patch("seed_main", "main.cpp", "int main(int argc, char* argv[])\n{\n",
          "#include <cstdlib>\nint main(int argc, char* argv[])\n{\n"
          "    // airec_jax peer patch: a chunked run offsets rand()'s default seed 1\n"
          '    if (const char* airec_seed = getenv("AIREC_CPP_SEED"))\n'
          "        srand(1u + 65536u * atoi(airec_seed));\n",
          "chunked runs: chunk c seeds the default stream (srand(1)) c past it, for the "
          "problems that never call RandomSeed"),
    Patch("steps", "mcts.cpp", '#include "mcts.h"\n',
          '#include "mcts.h"\n#include <cstdio>\n'
          "// airec_jax peer patch: count the simulated steps, report them at exit.\n"
          "long long airec_tree_steps = 0, airec_rollout_steps = 0, airec_searches = 0;\n"
          "static struct AirecStepReport { ~AirecStepReport() { std::fprintf(stderr, "
          '"airec_sim_steps tree=%lld rollout=%lld searches=%lld\\n", airec_tree_steps, '
          "airec_rollout_steps, airec_searches); } } airec_step_report;\n",
          "simulated steps counted for the cost model (scripts/step_cost.py)"),
    Patch("steps_tree", "mcts.cpp",
          "    bool terminal = Simulator.Step(state, action, observation, immediateReward);",
          "    ++airec_tree_steps;  // airec_jax peer patch\n"
          "    bool terminal = Simulator.Step(state, action, observation, immediateReward);",
          "tree steps counted"),
    Patch("steps_rollout", "mcts.cpp",
          "        terminal = Simulator.Step(state, action, observation, reward);",
          "        ++airec_rollout_steps;  // airec_jax peer patch\n"
          "        terminal = Simulator.Step(state, action, observation, reward);",
          "rollout steps counted"),
    Patch("steps_search", "experiment.cpp",
          "        int action = mcts->SelectAction(); ///MCTS search",
          "        extern long long airec_searches; ++airec_searches;  // airec_jax peer patch\n"
          "        int action = mcts->SelectAction(); ///MCTS search",
          "searches (real steps) counted, for the time per real step"),
)


# Patches that change the model the C++ plays rather than keep it from crashing or count
# its steps: ``--without-patch NAME`` builds the C++ without one of them, to see what the
# published code does (e.g. whether the leak explains a published number). The others are
# always applied: without ``glue`` Assembly reads past an empty vector, without
# ``hotel_ftable`` hotel RAGE aborts, and the counters are how the runs are read.
OPTIONAL_PATCHES = ("q27", "hotel_reset")


def patches_without(names=()) -> tuple:
    """PATCHES less ``names`` (each one of OPTIONAL_PATCHES, else PeerError)."""
    bad = sorted(set(names) - set(OPTIONAL_PATCHES))
    if bad:
        raise PeerError(f"--without-patch: {', '.join(bad)} cannot be left out; allowed: "
                        f"{', '.join(OPTIONAL_PATCHES)}")
    return tuple(p for p in PATCHES if p.name not in set(names))


# ---------------------------------------------------------------------------- input

def validate_source(source_dir: str) -> str:
    """The absolute path of the rageplan folder, or PeerError naming what is wrong."""
    if not source_dir or not os.path.exists(source_dir):
        raise PeerError(f"SOURCE_DIR {source_dir!r} does not exist (give a local copy of "
                        "DFKI-NI/intention_recognition_ros/src/rageplan)")
    if not os.path.isdir(source_dir):
        raise PeerError(f"SOURCE_DIR {source_dir!r} is not a folder")
    missing = [f for f in REQUIRED_FILES if not os.path.isfile(os.path.join(source_dir, f))]
    if missing:
        hint = ""
        for sub in ("src/rageplan", "rageplan"):
            if os.path.isfile(os.path.join(source_dir, sub, "main.cpp")):
                hint = f"; did you mean {os.path.join(source_dir, sub)}?"
                break
        raise PeerError(f"SOURCE_DIR {source_dir!r} is not the rageplan folder (missing "
                        f"{', '.join(missing)}){hint}")
    return os.path.abspath(source_dir)


def check_sims(sims: int) -> int:
    """The C++ planner runs 2**i simulations; return i."""
    if sims < 1 or sims & (sims - 1):
        raise PeerError(f"--sims must be a power of two (the C++ planner runs 2**i "
                        f"simulations), got {sims}")
    return int(math.log2(sims))


@dataclasses.dataclass(frozen=True)
class Cell:
    domain: str
    planner: str
    sims: int
    setting: str
    rollout: str = "uniform"
    rng: str = "threefry"         # our random generator (the C++ has its own)

    @property
    def name(self) -> str:
        # the sweep's cell names (options.variant_suffix: -preferred, -threefry13)
        return (f"{self.domain}-{self.setting}-{self.planner}-{self.sims}"
                + variant_suffix({"rollout": self.rollout, "rng": self.rng}))

    @property
    def knowledge(self) -> tuple:
        """(--rolloutKnowledge, --fTable) of the C++ planner."""
        rollout, ftable = PLANNER_KNOWLEDGE[self.planner]
        return (PREFERRED_KNOWLEDGE if self.rollout == "preferred" else rollout), ftable


def parse_cells(text: str, sims: int | None = None, setting: str | None = None,
                rollout: str = "uniform", rng: str = "threefry") -> list[Cell]:
    """``maintenance-pomcp,assembly-rage,hotel-pgs,rocksample-pomcp,...`` -> cells
    (default sims per domain). ``setting`` is Maintenance's (low, medium, high; default
    medium), the hotel's (default, p50 .. p95; default default) and RockSample's (7x8,
    11x11; default 7x8); Assembly has only ``default``. ``rollout`` (uniform, preferred)
    applies to the POMCP cells (PGS and RAGE roll out with PGS); ``rng`` (threefry,
    threefry13) is our side's random generator, for every cell."""
    if rollout not in ROLLOUTS:
        raise PeerError(f"--rollout must be one of {', '.join(ROLLOUTS)}; got {rollout!r}")
    if rng not in RNGS:
        raise PeerError(f"--rng must be one of {', '.join(RNGS)}; got {rng!r}")
    cells = []
    for item in (t.strip() for t in text.split(",")):
        if not item:
            continue
        domain, _, planner = item.partition("-")
        if domain not in DEFAULT_SIMS or planner not in PLANNER_KNOWLEDGE:
            raise PeerError(f"--cells: unknown cell {item!r}; use DOMAIN-PLANNER with DOMAIN "
                            f"in {', '.join(DEFAULT_SIMS)} and PLANNER in "
                            f"{', '.join(PLANNER_KNOWLEDGE)}")
        n = sims if sims is not None else DEFAULT_SIMS[domain]
        check_sims(n)
        s = DEFAULT_SETTING[domain] if setting is None or domain == "assembly" else setting
        if s not in SETTINGS[domain]:
            raise PeerError(f"--setting {s!r} is not a {domain} setting; allowed: "
                            f"{', '.join(SETTINGS[domain])}")
        cells.append(Cell(domain, planner, n, s, rollout if planner == "pomcp" else "uniform",
                          rng))
    if not cells:
        raise PeerError("--cells is empty")
    return cells


# ---------------------------------------------------------------------------- build

def source_hash(source_dir: str, without=()) -> str:
    """Content hash of the folder (names and bytes) plus the patch version, the patches
    left out and the flags."""
    left_out = f" without={','.join(sorted(without))}" if without else ""
    h = hashlib.sha256(f"patches={PATCH_VERSION}{left_out} flags={' '.join(CXXFLAGS)}\n"
                       .encode())
    for root, dirs, files in os.walk(source_dir):
        dirs.sort()
        for f in sorted(files):
            p = os.path.join(root, f)
            h.update(os.path.relpath(p, source_dir).encode() + b"\0")
            with open(p, "rb") as fh:
                h.update(fh.read())
            h.update(b"\0")
    return h.hexdigest()[:16]


def default_cache_root() -> str:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "airec_jax", "peer_cpp")


def source_commit(source_dir: str) -> str | None:
    """The git commit of SOURCE_DIR when it is inside a checkout, else None."""
    try:
        res = subprocess.run(["git", "-C", source_dir, "rev-parse", "HEAD"],
                             capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return res.stdout.strip() if res.returncode == 0 and res.stdout.strip() else None


def apply_patches(src: str, patches=PATCHES) -> list[str]:
    """Apply each patch to the copy in ``src``; PeerError if an anchor is not found once."""
    done = []
    for p in patches:
        path = os.path.join(src, p.path)
        try:
            with open(path, encoding="utf-8", errors="surrogateescape") as fh:
                text = fh.read()
        except OSError as e:
            raise PeerError(f"patch {p.name}: cannot read {p.path} ({e.strerror})") from None
        n = text.count(p.old)
        if n != 1:
            raise PeerError(f"patch {p.name}: expected text {p.old!r} {'not found' if n == 0 else f'found {n} times'} "
                            f"in {p.path} (not the published source?)")
        with open(path, "w", encoding="utf-8", errors="surrogateescape") as fh:
            fh.write(text.replace(p.old, p.new))
        done.append(p.name)
    return done


def find_compiler() -> str:
    cxx = os.environ.get("CXX", "g++")
    path = shutil.which(cxx)
    if path is None:
        raise PeerError(f"C++ compiler {cxx!r} not found: install one (Debian/Ubuntu: "
                        "apt-get update && apt-get install -y g++) or set CXX")
    return path


def build(source_dir: str, cache_root: str | None = None, rebuild: bool = False,
          log=print, without=()) -> dict:
    """Copy, patch and build the planner in ``cache_root/<hash>``; reuse a finished build.
    ``without``: optional patches left out (:data:`OPTIONAL_PATCHES`; its own build).

    Returns {"exe", "cache_dir", "hash", "patches", "compiler", "flags", "build_seconds",
    "cached"}."""
    import time
    patches = patches_without(without)
    source_dir = validate_source(source_dir)
    key = source_hash(source_dir, without)
    cache_dir = os.path.join(cache_root or default_cache_root(), key)
    exe = os.path.join(cache_dir, EXE_NAME)
    ok_marker = os.path.join(cache_dir, "BUILD_OK")
    cxx = find_compiler()
    info = {"exe": exe, "cache_dir": cache_dir, "hash": key,
            "patches": [p.name for p in patches], "compiler": cxx,
            "compiler_version": _first_line([cxx, "--version"]), "flags": list(CXXFLAGS)}
    if not rebuild and os.path.isfile(ok_marker) and os.access(exe, os.X_OK):
        return {**info, "build_seconds": 0.0, "cached": True}
    src = os.path.join(cache_dir, "src")
    if os.path.exists(cache_dir):
        shutil.rmtree(cache_dir)
    shutil.copytree(source_dir, src, symlinks=False)
    apply_patches(src, patches)
    sources = sorted(f for f in os.listdir(src) if f.endswith(".cpp"))
    cmd = ["nice", cxx, *CXXFLAGS, "-o", exe, *sources]
    log(f"building the C++ planner in {cache_dir} ({len(sources)} files, about a minute)")
    t0 = time.perf_counter()
    res = subprocess.run(cmd, cwd=src, capture_output=True, text=True)
    seconds = time.perf_counter() - t0
    log_path = os.path.join(cache_dir, "build.log")
    with open(log_path, "w") as fh:
        fh.write(" ".join(cmd) + "\n" + res.stdout + res.stderr)
    if res.returncode != 0 or not os.access(exe, os.X_OK):
        first = next((ln for ln in res.stderr.splitlines() if "error" in ln), "")
        raise PeerError(f"build failed (exit {res.returncode}; log {log_path})"
                        + (f": {first.strip()}" if first else ""))
    with open(ok_marker, "w") as fh:
        fh.write(" ".join(cmd) + "\n")
    return {**info, "build_seconds": seconds, "cached": False}


def _first_line(cmd) -> str:
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=10)
        return (res.stdout or res.stderr).splitlines()[0].strip()
    except (OSError, subprocess.SubprocessError, IndexError):
        return ""


# ---------------------------------------------------------------------------- run

def problem_file(cell: Cell) -> tuple[str, str]:
    """(--problem value, input file text) for a cell."""
    if cell.domain == "maintenance":
        return "incorap_mini", (f"problem incorap_mini\n"
                                f"expertise {MAINTENANCE_EXPERTISE[cell.setting]}\n")
    if cell.domain == "hotel":
        return "hotel", hotel_problem_text(cell.setting)
    if cell.domain == "rocksample":     # read off the command line (--size, --number)
        return "rocksample", "problem rocksample\n"
    return "assembly", "problem assembly\n"


def hotel_problem_text(setting: str) -> str:
    """The authors' hotel problem file of a setting, value for value: ``hotel.prob`` for
    ``default``, ``ECMR/insectHotel<i>.prob`` for ``p50`` .. ``p95`` (the same lines; only
    hotel.prob has the ``entropy`` line, at its default 0.5)."""
    lines = ["problem hotel", "expertise 0.9", f"perceive {HOTEL_ACCURACY[setting]}",
             "bringSuccess 1.0", "activation -6", "discount 0.99", "fDiscount 0.5",
             "PGSAlpha 10", f"transitionRate {HOTEL_TRANSITION_RATE}"]
    if setting == "default":
        lines.append("entropy 0.5")
    return "\n".join(lines) + "\n"


def cpp_args(cell: Cell, episodes: int, input_file: str, output_file: str) -> list[str]:
    problem, _ = problem_file(cell)
    doubles = check_sims(cell.sims)
    rollout, ftable = cell.knowledge
    size = []
    if cell.domain == "rocksample":
        n, k = ROCKSAMPLE_SIZES[cell.setting]
        size = ["--size", str(n), "--number", str(k)]
    return ["--problem", problem, *size, "--inputFile", input_file,
            "--minDoubles", str(doubles), "--maxDoubles", str(doubles),
            "--numSteps", "100", "--runs", str(episodes),
            "--rolloutKnowledge", str(rollout), "--fTable", str(ftable),
            "--verbose", "0", "--timeout", str(CPP_TIMEOUT_ARG), "--outputFile", output_file]


_EP_DISC = re.compile(r"^Discounted return = (\S+), average = ", re.M)
_EP_UNDISC = re.compile(r"^Undiscounted return = (\S+), average = ", re.M)
_SUM_DISC = re.compile(r"^Discounted return = (\S+) \+- (\S+)\s*$", re.M)
_RUNS = re.compile(r"^Runs = (\d+)\s*$", re.M)
_TERMINAL = re.compile(r"^(Terminal state reached\.|Terminated)\s*$", re.M)


def parse_cpp_output(text: str, episodes: int | None = None) -> dict:
    """Per-episode returns and the summary of one C++ run's stdout; PeerError if unusable.
    The mean and SE are :func:`airec_jax.stats.mean_se`'s, as for our own cells."""
    # Imported here, not at the top: scripts/peer_cpp.py loads this file by path before
    # the repository is on sys.path (airec_jax.stats needs numpy only, no JAX).
    from airec_jax.stats import mean_se
    disc = [float(x) for x in _EP_DISC.findall(text)]
    undisc = [float(x) for x in _EP_UNDISC.findall(text)]
    runs = _RUNS.findall(text)
    if not disc or len(disc) != len(undisc) or not runs:
        raise PeerError("could not parse the C++ planner's output (no per-episode "
                        "'Discounted return = X, average = Y' lines or no 'Runs =' line)")
    if int(runs[-1]) != len(disc):
        raise PeerError(f"C++ output: 'Runs = {runs[-1]}' but {len(disc)} episode returns")
    if episodes is not None and len(disc) != episodes:
        raise PeerError(f"the C++ planner ran {len(disc)} of {episodes} episodes "
                        "(its wall-clock limit?)")
    m, se = mean_se(disc)
    summary = _SUM_DISC.findall(text)
    if summary and not math.isclose(float(summary[-1][0]), m, rel_tol=1e-4, abs_tol=1e-3):
        raise PeerError(f"C++ output: summary mean {summary[-1][0]} disagrees with the "
                        f"per-episode mean {m:.4f}")
    um, use = mean_se(undisc)
    return {"episode_returns": disc, "episode_undiscounted_returns": undisc,
            "discounted_return_mean": m, "discounted_return_se": se,
            "undiscounted_return_mean": um, "undiscounted_return_se": use,
            "terminated": len(_TERMINAL.findall(text))}


def run_cpp(exe: str, cell: Cell, episodes: int, workdir: str, core: int | None,
            seed_offset: int = 0) -> dict:
    """One timed C++ run of a cell: wall_seconds (the process's wall time) and
    cpu_seconds (its user + system CPU time, which other load on the core does not
    inflate). ``seed_offset``: the ``seed`` patch's AIREC_CPP_SEED (0: the published
    stream)."""
    import resource
    import time
    os.makedirs(workdir, exist_ok=True)
    _, text = problem_file(cell)
    with open(os.path.join(workdir, "problem.prob"), "w") as fh:
        fh.write(text)
    cmd = [exe, *cpp_args(cell, episodes, "problem.prob", "summary.txt")]
    if core is not None:
        cmd = ["taskset", "-c", str(core), *cmd]
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    env = dict(os.environ, AIREC_CPP_SEED=str(seed_offset))
    res = subprocess.run(cmd, cwd=workdir, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
    with open(os.path.join(workdir, "stdout.txt"), "w") as fh:
        fh.write(res.stdout + res.stderr)
    if res.returncode != 0:
        raise PeerError(f"the C++ planner failed on {cell.name} (exit {res.returncode}; "
                        f"output in {workdir}/stdout.txt)")
    return {**parse_cpp_output(res.stdout, episodes), **parse_step_counts(res.stderr),
            "wall_seconds": wall, "cpu_seconds": cpu, "command": cmd,
            "cpp_seed": seed_offset}



def chunk_sizes(episodes: int, chunk: int) -> list[int]:
    """Episodes of each chunk of a chunked run: ``chunk`` each, the last the rest."""
    return [min(chunk, episodes - first) for first in range(0, episodes, chunk)]


def merge_chunks(chunks: list[dict]) -> dict:
    """One run's record from its chunks in order (run_cpp results, chunk c seeded c):
    the per-episode returns joined, mean and SE over all of them
    (:func:`airec_jax.stats.mean_se`, as for one run), seconds and step counts summed."""
    from airec_jax.stats import mean_se
    disc = [x for c in chunks for x in c["episode_returns"]]
    undisc = [x for c in chunks for x in c["episode_undiscounted_returns"]]
    m, se = mean_se(disc)
    um, use = mean_se(undisc)
    out = {"episode_returns": disc, "episode_undiscounted_returns": undisc,
           "discounted_return_mean": m, "discounted_return_se": se,
           "undiscounted_return_mean": um, "undiscounted_return_se": use,
           "terminated": sum(c["terminated"] for c in chunks),
           "wall_seconds": sum(c["wall_seconds"] for c in chunks),
           "cpu_seconds": sum(c["cpu_seconds"] for c in chunks),
           "command": chunks[0]["command"]}
    for k in ("tree_steps", "rollout_steps", "searches"):
        if all(k in c for c in chunks):
            out[k] = sum(c[k] for c in chunks)
    return out


def stopped_chunks(json_path: str, build_hash: str, episodes: int, chunk: int) -> dict:
    """{cell name: its record} of the chunked run that ``json_path`` holds (nothing if the
    file does not exist); a record's finished chunks are ``record["cpp"]["chunks"]``.
    PeerError if it holds another run: another build, episode count or chunk size, or no
    chunks at all."""
    import json
    if not os.path.exists(json_path):
        return {}
    try:
        with open(json_path) as fh:
            doc = json.load(fh)
        mine = (doc["peer"]["source_hash"], doc["episodes"], doc.get("cpp_chunk_episodes"))
        cells = {r["cell"]: r for r in doc["cells"]}
        for r in cells.values():
            if not isinstance(r["cpp"]["chunks"], list):
                raise TypeError("chunks is not a list")
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise PeerError(f"--json {json_path}: not a chunked run's file to resume "
                        f"({type(e).__name__}: {e}); remove it or choose another path") from None
    want = (build_hash, episodes, chunk)
    if mine != want:
        raise PeerError(f"--json {json_path} holds another run (build {mine[0]}, "
                        f"{mine[1]} episodes, chunks of {mine[2]}; this one: build "
                        f"{want[0]}, {episodes} episodes, chunks of {chunk}); remove it or "
                        "choose another path")
    return cells


def run_cpp_chunks(exe: str, cell: Cell, episodes: int, chunk: int, workdir: str,
                   core: int | None, done: list[dict], save) -> list[dict]:
    """A chunked C++ run of a cell: chunk c (:func:`chunk_sizes`) is its own process
    seeded c (the ``seed`` patch). ``done``: the chunks a stopped run finished (kept, not
    rerun); after each new chunk ``save(chunks)`` is called, so a run that is stopped
    loses at most the chunk under way. Returns every chunk."""
    sizes = chunk_sizes(episodes, chunk)
    try:
        got = [c["episodes"] for c in done]
        seeds = [c["cpp_seed"] for c in done]
    except (KeyError, TypeError):
        raise PeerError("the stopped run's chunks lack their 'episodes' or 'cpp_seed' "
                        "(not written by this script?)") from None
    if got != sizes[:len(got)] or seeds != list(range(len(done))):
        raise PeerError(f"the stopped run's chunks (episodes {got}) are not the first chunks "
                        f"of {episodes} episodes in chunks of {chunk} ({sizes})")
    chunks = list(done)
    for c in range(len(chunks), len(sizes)):
        r = run_cpp(exe, cell, sizes[c], os.path.join(workdir, f"chunk{c}"), core,
                    seed_offset=c)
        chunks.append({**r, "episodes": sizes[c]})
        save(list(chunks))
    return chunks


_STEPS = re.compile(r"^airec_sim_steps tree=(\d+) rollout=(\d+) searches=(\d+)\s*$", re.M)


def parse_step_counts(stderr: str) -> dict:
    """What the ``steps`` patches report: {"tree_steps", "rollout_steps", "searches"}
    (empty if the line is missing, e.g. a build from before the patch)."""
    m = _STEPS.findall(stderr)
    if not m:
        return {}
    return {"tree_steps": int(m[-1][0]), "rollout_steps": int(m[-1][1]),
            "searches": int(m[-1][2])}


def ours_command(cell: Cell, episodes: int, seed: int, json_path: str, core: int | None,
                 python: str) -> list[str]:
    cmd = [python, "-m", "airec_jax.cli", "run", "--domain", cell.domain,
           "--setting", cell.setting, "--planner", cell.planner, "--sims", str(cell.sims),
           "--episodes", str(episodes), "--seed", str(seed), "--json", json_path]
    if cell.domain == "hotel":
        cmd += ["--transition-rate", str(HOTEL_TRANSITION_RATE)]
    if cell.rollout != "uniform":
        cmd += ["--rollout", cell.rollout]
    if cell.rng != "threefry":
        cmd += ["--rng", cell.rng]
    return ["taskset", "-c", str(core), *cmd] if core is not None else cmd


def summarise(walls: list[float]) -> float:
    """The fastest of the repeats (the least disturbed by other load)."""
    return min(walls)
