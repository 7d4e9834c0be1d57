"""scripts/hlo_copies.py finds large copies and names their computation (its parser, on
a hand-written HLO text; the compile itself is what the script is for)."""
import importlib.util
import os

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

HLO = """\
%body.1 (p: (s32[8,1025,7])) -> (s32[8,1025,7]) {
  %p = (s32[8,1025,7]{2,1,0}) parameter(0)
  %gte.3 = s32[8,1025,7]{2,1,0} get-tuple-element(%p), index=0
  %copy.7 = s32[8,1025,7]{2,1,0} copy(%gte.3), metadata={op_name="x"}
  %copy.8 = f32[8,7]{1,0} copy(%gte.9)
}

ENTRY %main.2 (a: f32[4,4096]) -> f32[4,4096] {
  %copy.1 = f32[4,4096]{1,0} copy(%a)
}
"""


def _script():
    spec = importlib.util.spec_from_file_location(
        "hlo_copies", os.path.join(ROOT, "scripts", "hlo_copies.py"))
    mod = importlib.util.module_from_spec(spec)
    flags = os.environ.get("XLA_FLAGS")
    try:
        spec.loader.exec_module(mod)
    finally:     # the script pins one device for its own process: keep it out of ours
        if flags is None:
            os.environ.pop("XLA_FLAGS", None)
        else:
            os.environ["XLA_FLAGS"] = flags
    return mod


def test_large_copies_are_listed_with_their_computation():
    found = _script().copies(HLO, 4096)
    assert found == [("body.1", "copy.7", "s32", (8, 1025, 7), "gte.3"),
                     ("main.2", "copy.1", "f32", (4, 4096), "a")]
    assert _script().copies(HLO, 10 ** 6) == []
