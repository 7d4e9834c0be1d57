"""Benchmarks and the peer runs beside other planners (pomdp_py, the authors' C++). Imports play and below."""
