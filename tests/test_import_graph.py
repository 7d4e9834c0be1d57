"""The package's folders are layers (scripts/import_graph.py): no import cycle, lazy
imports included, and no import from a lower folder to a higher one or between peers."""
import os

from tests.helpers import load_script

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
graph_mod = load_script("import_graph")


def test_no_cycle_and_no_import_against_the_layers():
    graph = graph_mod.edges(graph_mod.modules())
    assert graph_mod.cycles(graph, lazy_ok=False) == []
    assert graph_mod.layer_violations(graph) == []
    # every module sits in a layer, and every folder of the package is one
    for m in graph:
        graph_mod.unit_of(m)
    folders = {m.split(".")[1] for m in graph if m.startswith("airec_jax.") and
               os.path.isdir(os.path.join(REPO, "airec_jax", m.split(".")[1]))}
    assert folders == {"xla", "model", "search", "play", "analysis", "bench",
                       "experiments", "cli"}


def test_the_checks_catch_what_they_are_for():
    up = {"airec_jax.search.tree": {"airec_jax.play.runner": True},
          "airec_jax.play.runner": {"airec_jax.search.tree": False}}
    bad = graph_mod.layer_violations(up)
    assert [(a, b) for a, b, _ in bad] == [("airec_jax.search.tree", "airec_jax.play.runner")]
    assert "above it" in bad[0][2]
    assert graph_mod.cycles(up, lazy_ok=False)            # a lazy import still couples
    assert graph_mod.cycles(up, lazy_ok=True) == []
    peers = {"airec_jax.bench.peer": {"airec_jax.analysis.fit": False},
             "airec_jax.analysis.fit": {}}
    assert "peer folder" in graph_mod.layer_violations(peers)[0][2]
    ok = {"airec_jax.cli.args": {"airec_jax.play.runner": False, "airec_jax.options": False},
          "airec_jax.model.registry": {"domains.tiger": True},
          "domains.tiger": {"airec_jax.model.domain": False}}
    assert graph_mod.layer_violations(ok) == []
