"""`python -m dataset_tools ...` is the same as `slotwm-data ...`."""

import sys

from .cli import main

if __name__ == "__main__":  # worker processes import this module too: they must not run the CLI
    sys.exit(main())
