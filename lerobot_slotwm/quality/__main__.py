"""`python -m lerobot_slotwm.quality ...` is the same as `slotwm-quality ...`."""

import sys

from lerobot_slotwm.quality.cli import main

if __name__ == "__main__":
    sys.exit(main())
