"""``python -m rodfmu ARGS`` is the ``rodfmu ARGS`` command line."""
import sys

from .cli import main

sys.exit(main())
