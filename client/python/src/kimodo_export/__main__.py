"""python3 -m kimodo_export push|ping|stats (see cli.py)."""
import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
