"""scripts/hlo_copies.py finds large copies and names their computation (its parser, on
a hand-written HLO text; the compile itself is what the script is for)."""
from tests.helpers import load_script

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
    return load_script("hlo_copies")


def test_large_copies_are_listed_with_their_computation():
    found = _script().copies(HLO, 4096)
    assert found == [("body.1", "copy.7", "s32", (8, 1025, 7), "gte.3"),
                     ("main.2", "copy.1", "f32", (4, 4096), "a")]
    assert _script().copies(HLO, 10 ** 6) == []
