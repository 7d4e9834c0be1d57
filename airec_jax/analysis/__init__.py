"""After the runs: the worker-model fit and the episode viewer. Imports play and below."""
