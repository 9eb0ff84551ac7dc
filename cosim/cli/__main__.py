"""``python -m cosim.cli SUBCOMMAND ...``: the same as ``exo-cosim SUBCOMMAND ...``."""
import sys

from cosim.cli.entry import main

sys.exit(main())
