"""``python3 -m airec_jax.cli``: the ``airec`` command."""
import sys

from airec_jax.cli import main

sys.exit(main())
