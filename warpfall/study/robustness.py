"""``python -m warpfall.study.robustness``, the command committed results record: runs
``python -m warpfall.study.evaluation.robustness``."""

import sys

if __name__ == "__main__":
    from warpfall.study.evaluation.robustness import main

    sys.exit(main())
