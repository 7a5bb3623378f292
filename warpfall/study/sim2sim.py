"""``python -m warpfall.study.sim2sim``, the command committed results record: runs
``python -m warpfall.study.evaluation.sim2sim``."""

import sys

if __name__ == "__main__":
    from warpfall.study.evaluation.sim2sim import main

    sys.exit(main())
