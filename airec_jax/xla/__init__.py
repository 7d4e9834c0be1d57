"""How our programs are compiled and run on XLA: the small-loop flag, the classic CPU fusion emitter,
and the unrolled threefry lowering. Below everything else."""
