"""Registered domains and their settings: the names the CLI and sweeps accept.

A setting either changes traced parameters (e.g. Maintenance expertise; settings that share
array shapes can run in one batch) or selects a differently-shaped domain instance
(e.g. the Assembly layouts).
"""
from __future__ import annotations

import functools

from airec_jax.domain import DomainSpec


@functools.lru_cache(maxsize=None)
def _table():
    from domains import assembly, maintenance, rocksample, tiger

    m = maintenance.Maintenance()
    table = {
        "maintenance": {
            name: DomainSpec(m, {"expertise": e}, f"worker expertise {e}")
            for name, e in maintenance.EXPERTISE.items()
        },
        "assembly": {
            "default": DomainSpec(assembly.Assembly(assembly.MODEL_LAYOUT), {},
                                  "the model's 7-container layout (DOMAINS.md B)"),
            "paper": DomainSpec(assembly.Assembly(assembly.PAPER_LAYOUT), {},
                                "the paper's 6-container layout (DOMAINS.md section 5)"),
        },
        "tiger": {"default": DomainSpec(tiger.Tiger(), {}, "Kaelbling et al. 1998")},
        "rocksample": {
            "7x8": DomainSpec(rocksample.RockSample(7, 8), {}, "RockSample(7,8)"),
            "11x11": DomainSpec(rocksample.RockSample(11, 11), {}, "RockSample(11,11)"),
        },
    }
    return table


DEFAULT_SETTING = {"maintenance": "medium", "assembly": "default", "tiger": "default",
                   "rocksample": "7x8"}


def domain_names():
    return sorted(_table())


def setting_names(domain: str):
    return list(_table()[domain])


def get(domain: str, setting: str | None = None) -> DomainSpec:
    """Look up a (domain, setting); ValueError naming the allowed values otherwise."""
    table = _table()
    if domain not in table:
        raise ValueError(f"unknown domain {domain!r}; allowed: {', '.join(sorted(table))}")
    setting = DEFAULT_SETTING[domain] if setting is None else setting
    if setting not in table[domain]:
        raise ValueError(f"unknown setting {setting!r} for domain {domain!r}; allowed: "
                         f"{', '.join(table[domain])}")
    return table[domain][setting]
