"""``python -m warpfall.study.bench``, the command committed results record: runs
``python -m warpfall.study.evaluation.bench``."""

import sys

if __name__ == "__main__":
    from warpfall.study.evaluation.bench import main

    sys.exit(main())
