"""``python -m warpfall.study.freefall``, the command committed results record: runs
``python -m warpfall.study.clustering.freefall``."""

import sys

if __name__ == "__main__":
    from warpfall.study.clustering.freefall import main

    sys.exit(main())
