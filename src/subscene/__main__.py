"""``python -m subscene``: the workflow's rules start the package this way, through the
interpreter that runs Snakemake, so they need no ``subscene`` on PATH."""

import sys

from subscene.cli import main

sys.exit(main())
