"""``python -m warpfall.study.oracle``, the command committed results record: runs
``python -m warpfall.study.evaluation.oracle``."""

import sys

if __name__ == "__main__":
    from warpfall.study.evaluation.oracle import main

    sys.exit(main())
