"""Named sweeps: ``paper`` (the paper's full grid), ``quick`` (the same problems, small
budgets) and ``smoke`` (a tiny end-to-end check for the README and CI).

Each preset is a function returning a raw config dict in the TOML schema of
``sweep.parse_config``, so presets and config files go through the same validation.
"""
from __future__ import annotations

from typing import Optional

MAINTENANCE_SETTINGS = ("low", "medium", "high")
MAINTENANCE_MIN_SIMS = 32      # the paper's Figure 1 starts at 32 simulations
ASSEMBLY_MIN_SIMS = 256        # ... and its Assembly figure at 256
PAPER_MAX_SIMS = 131072        # 2 ** 17, the last point of every curve and Table 1
# Sized so the quick preset takes about 20 minutes on 2 cores (RAGE dominates).
QUICK_MAINTENANCE_MAX = 128
QUICK_ASSEMBLY_MAX = 256


def doubling(lo: int, hi: int) -> list:
    """lo, 2 lo, 4 lo, ... up to hi (inclusive); empty when hi < lo."""
    out, s = [], lo
    while s <= hi:
        out.append(s)
        s *= 2
    return out


def _problems(maintenance_max, assembly_max, planners, assembly_setting="default"):
    probs = []
    m = doubling(MAINTENANCE_MIN_SIMS, maintenance_max)
    if m:
        probs.append({"domain": "maintenance", "settings": list(MAINTENANCE_SETTINGS),
                      "planners": list(planners), "sims": m})
    a = doubling(ASSEMBLY_MIN_SIMS, assembly_max)
    if a:
        probs.append({"domain": "assembly", "settings": [assembly_setting],
                      "planners": list(planners), "sims": a})
    return probs


def paper(max_sims: Optional[int] = None, episodes: int = 100, pgs: bool = True,
          seed: int = 0) -> dict:
    """Figure 1 (Maintenance low/medium/high, 32..131072 sims), the Assembly figure
    (256..131072) and Table 1; POMCP and RAGE, plus PGS as an extra planner."""
    cap = PAPER_MAX_SIMS if max_sims is None else max_sims
    planners = ["pomcp", "rage"] + (["pgs"] if pgs else [])
    return {"out": "results/paper", "seed": seed, "episodes": episodes,
            "problem": _problems(cap, cap, planners)}


def quick(max_sims: Optional[int] = None, episodes: int = 100, pgs: bool = False,
          seed: int = 0, maintenance_max: int = QUICK_MAINTENANCE_MAX,
          assembly_max: int = QUICK_ASSEMBLY_MAX) -> dict:
    """The paper's problems and planners at small budgets. ``max_sims`` (``--max-sims``)
    sets both caps at once; otherwise Maintenance goes to ``maintenance_max`` and
    Assembly to ``assembly_max``."""
    if max_sims is not None:
        maintenance_max = assembly_max = max_sims
    planners = ["pomcp", "rage"] + (["pgs"] if pgs else [])
    return {"out": "results/quick", "seed": seed, "episodes": episodes,
            "problem": _problems(maintenance_max, assembly_max, planners)}


def smoke(max_sims: Optional[int] = None, episodes: int = 8, pgs: bool = False,
          seed: int = 0) -> dict:
    """A few minutes end to end: Maintenance medium and Assembly, POMCP and RAGE."""
    planners = ["pomcp", "rage"] + (["pgs"] if pgs else [])
    m_sims, a_sims = [32, 64], [64]
    if max_sims is not None:
        m_sims = [s for s in m_sims if s <= max_sims] or [max_sims]
        a_sims = [s for s in a_sims if s <= max_sims] or [max_sims]
    return {"out": "results/smoke", "seed": seed, "episodes": episodes,
            "problem": [
                {"domain": "maintenance", "settings": ["medium"], "planners": planners,
                 "sims": m_sims},
                {"domain": "assembly", "settings": ["default"], "planners": planners,
                 "sims": a_sims},
            ]}


PRESETS = {"paper": paper, "quick": quick, "smoke": smoke}


def get(name: str, max_sims: Optional[int] = None, episodes: Optional[int] = None,
        pgs: Optional[bool] = None, seed: Optional[int] = None) -> dict:
    """A preset's raw config; None keeps the preset's default for that argument."""
    from airec_jax.config import ConfigError
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; allowed: {', '.join(PRESETS)}")
    kw = {k: v for k, v in dict(max_sims=max_sims, episodes=episodes, pgs=pgs,
                                seed=seed).items() if v is not None}
    cfg = PRESETS[name](**kw)
    if not cfg["problem"]:
        raise ConfigError(f"preset {name!r}: empty grid with --max-sims {max_sims}")
    return cfg
