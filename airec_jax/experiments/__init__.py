"""Sweeps (cells, chunks, configs, presets, Ray) and their figures. Imports play and below."""
