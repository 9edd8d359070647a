"""`python -m vlfgl`: the `vlfgl` command."""
import sys

from .cli import main

sys.exit(main())
