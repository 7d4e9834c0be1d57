"""Playing episodes: beliefs, the real step, the stream and batch runners, the reference and
lock-step runners, the memory preflight, traces and evaluate (runner). Imports search and below."""
