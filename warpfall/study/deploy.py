"""``python -m warpfall.study.deploy``, the command committed results record: runs
``python -m warpfall.study.evaluation.deploy``."""

import sys

if __name__ == "__main__":
    from warpfall.study.evaluation.deploy.cli import main

    sys.exit(main())
