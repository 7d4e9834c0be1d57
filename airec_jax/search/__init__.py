"""The search layer: the static-capacity tree, the rules both searches share, the readable
sequential search, the lane engine, relevance (PGS, IRE) and capacity buckets. Imports model and below."""
