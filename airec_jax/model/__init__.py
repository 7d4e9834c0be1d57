"""The model layer: the domain protocol and check_domain, the registry of domains and settings,
the intention readout. Imports only the top-level base modules (options, config, io, stats)
and xla."""
