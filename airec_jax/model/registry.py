"""Registered domains and their settings: the names the CLI and sweeps accept.

A setting either changes traced parameters (e.g. Maintenance expertise; settings that share
array shapes can run in one batch) or selects a differently-shaped domain instance
(e.g. the Assembly layouts).

User domains resolve here too (:func:`resolve`): ``"package.module:ClassName"`` (a
:class:`~airec_jax.model.domain.Domain` subclass, instantiated with no arguments, an instance
attribute of the module, or a factory: a function called with no arguments that returns
a Domain, e.g. a :class:`~airec_jax.model.tabular.TabularDomain`), imported from the current folder or ``sys.path``, or a
``Domain`` instance. Its settings are its own ``settings()`` mapping {name: parameter
overrides} if it has one (default: the first), else one setting ``"default"``.
:func:`~airec_jax.model.domain.check_domain` runs on it first; its message (or an import
problem) is a ValueError naming the domain.
"""
from __future__ import annotations

import functools

import importlib
import os
import sys

from airec_jax.model.domain import Domain, DomainCheckError, DomainSpec, check_domain


@functools.lru_cache(maxsize=None)
def _table():
    from domains import assembly, hotel, maintenance, rocksample, tiger

    m = maintenance.Maintenance()
    table = {
        "maintenance": {
            name: DomainSpec(m, {"expertise": e}, f"worker expertise {e}")
            for name, e in maintenance.EXPERTISE.items()
        },
        "assembly": {
            "default": DomainSpec(assembly.Assembly(assembly.MODEL_LAYOUT), {},
                                  "the model's 7-container layout "
                                  "(docs/models.md#assembly-layouts)"),
            "paper": DomainSpec(assembly.Assembly(assembly.PAPER_LAYOUT), {},
                                "the paper's 6-container layout "
                                "(docs/models.md#assembly-layouts)"),
        },
        "tiger": {"default": DomainSpec(tiger.Tiger(), {}, "Kaelbling et al. 1998")},
        # docs/hotel.md#settings: default = hotel.prob, p50 .. p95 = the ECMR files.
        "hotel": {
            name: DomainSpec(hotel.Hotel(), params,
                             "hotel.prob (perceive 0.95)" if name == "default" else
                             f"ECMR {hotel.ECMR_FILE[name]} (perceive {params['accuracy']})")
            for name, params in hotel.Hotel().settings().items()
        },
        "rocksample": {
            "7x8": DomainSpec(rocksample.RockSample(7, 8), {}, "RockSample(7,8)"),
            "11x11": DomainSpec(rocksample.RockSample(11, 11), {}, "RockSample(11,11)"),
        },
    }
    return table


DEFAULT_SETTING = {"maintenance": "medium", "assembly": "default", "tiger": "default",
                   "rocksample": "7x8", "hotel": "default"}


def domain_names():
    """The registered domain names (user domains are written ``module:Class``)."""
    return sorted(_table())


def is_user_ref(domain) -> bool:
    """A ``package.module:ClassName`` reference (not a registered name)."""
    return isinstance(domain, str) and ":" in domain


def _import_ref(ref: str):
    mod_name, _, attr = ref.partition(":")
    if not mod_name or not attr:
        raise ValueError(f"domain {ref!r}: write a user domain as package.module:ClassName")
    cwd = os.getcwd()
    if cwd not in sys.path and "" not in sys.path:
        sys.path.insert(0, cwd)
    try:
        module = importlib.import_module(mod_name)
    except Exception as e:  # noqa: BLE001 - one line naming the domain
        raise ValueError(f"domain {ref!r}: cannot import module {mod_name!r} (from the "
                         f"current folder or sys.path): {type(e).__name__}: {e}") from None
    obj = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ValueError(f"domain {ref!r}: module {mod_name!r} has no attribute {attr!r}")
        obj = getattr(obj, part)
    if isinstance(obj, type):
        if not issubclass(obj, Domain):
            raise ValueError(f"domain {ref!r}: {attr} is not a subclass of "
                             "airec_jax.model.domain.Domain")
        try:
            obj = obj()
        except Exception as e:  # noqa: BLE001
            raise ValueError(f"domain {ref!r}: {attr}() (no arguments) failed: "
                             f"{type(e).__name__}: {e}") from None
    elif callable(obj) and not isinstance(obj, Domain):
        # A factory: a function (no arguments) that builds the domain, e.g. one that
        # returns a TabularDomain from its tables.
        try:
            obj = obj()
        except Exception as e:  # noqa: BLE001
            raise ValueError(f"domain {ref!r}: {attr}() (a factory, no arguments) failed: "
                             f"{type(e).__name__}: {e}") from None
        if not isinstance(obj, Domain):
            raise ValueError(f"domain {ref!r}: the factory {attr}() must return a Domain "
                             f"instance, got {type(obj).__name__}")
    if not isinstance(obj, Domain):
        raise ValueError(f"domain {ref!r}: {attr} is neither a Domain subclass, a Domain "
                         f"instance nor a factory returning one (got {type(obj).__name__})")
    return obj


@functools.lru_cache(maxsize=None)
def _checked(domain: Domain) -> Domain:
    """``domain`` after check_domain (once per domain); ValueError with its message."""
    try:
        check_domain(domain)
    except DomainCheckError as e:
        raise ValueError(str(e)) from None
    return domain


@functools.lru_cache(maxsize=None)
def _load_ref(ref: str) -> Domain:
    return _checked(_import_ref(ref))


def user_settings(domain: Domain) -> dict:
    """{setting: DomainSpec} of a user domain: its ``settings()`` (or {"default": {}})."""
    fn = getattr(domain, "settings", None)
    raw = fn() if callable(fn) else {"default": {}}
    if not isinstance(raw, dict) or not raw or not all(
            isinstance(k, str) and isinstance(v, dict) for k, v in raw.items()):
        raise ValueError(f"domain {domain.name!r}: settings() must return a non-empty dict "
                         f"{{name: {{parameter: value}}}}, got {raw!r}")
    out = {}
    for name, overrides in raw.items():
        try:
            domain.make_params(**overrides)
        except ValueError as e:
            raise ValueError(f"domain {domain.name!r}: setting {name!r}: {e}") from None
        out[name] = DomainSpec(domain, dict(overrides), f"{domain.name} {name}")
    return out


def _settings(domain) -> dict:
    """{setting: DomainSpec} of a registered name, a module:Class reference or an
    instance; ValueError naming the domain otherwise."""
    if isinstance(domain, Domain):
        try:
            hash(domain)
        except TypeError as e:
            raise ValueError(f"check_domain({domain.name}): a domain must be hashable (a "
                             f"frozen dataclass): {e}") from None
        return user_settings(_checked(domain))
    if is_user_ref(domain):
        return user_settings(_load_ref(domain))
    if not isinstance(domain, str):
        raise TypeError(f"domain must be a registered name, 'package.module:ClassName' "
                        f"or a Domain instance, got {type(domain).__name__}")
    table = _table()
    if domain not in table:
        raise ValueError(f"unknown domain {domain!r}; allowed: {', '.join(sorted(table))} "
                         "or package.module:ClassName")
    return table[domain]


def setting_names(domain):
    return list(_settings(domain))


def default_setting(domain) -> str:
    """The setting used when none is given: the registry's, or a user domain's first."""
    if isinstance(domain, str) and domain in DEFAULT_SETTING:
        return DEFAULT_SETTING[domain]
    return next(iter(_settings(domain)))


def display_name(domain) -> str:
    """How records name ``domain``: the name or reference given, or an instance's name."""
    return domain.name if isinstance(domain, Domain) else domain


def resolve(domain, setting: str | None = None):
    """(setting name, DomainSpec) of a registered name, a module:Class reference or a
    Domain instance; ValueError naming the allowed values otherwise."""
    table = _settings(domain)
    if setting is None:
        setting = default_setting(domain)
    if setting not in table:
        raise ValueError(f"unknown setting {setting!r} for domain {display_name(domain)!r}; "
                         f"allowed: {', '.join(table)}")
    return setting, table[setting]


def get(domain, setting: str | None = None) -> DomainSpec:
    """Look up a (domain, setting); ValueError naming the allowed values otherwise."""
    return resolve(domain, setting)[1]
