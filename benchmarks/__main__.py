"""``python -m benchmarks [--quick] [--output DIR] [--select REGEX]``."""
import sys

from .suite import main

if __name__ == "__main__":
    sys.exit(main())
