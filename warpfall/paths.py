"""Where the repository keeps things: the model, results, policies, runs and docs.

Every default path of the CLIs is built here, so that a checkout can be read from one place.
The robot model sits beside the package in both installs (a wheel ships ``models/miroki.usda``
there, pyproject.toml); the committed artifacts and the outputs are the checkout's: the package's
own, or the current directory when the package is installed from a wheel.
"""

from pathlib import Path

PACKAGE_ROOT = Path(__file__).resolve().parent.parent
"""The folder that holds ``warpfall/``, ``kernels/`` and ``models/``: the checkout, or site-packages."""
ROOT = PACKAGE_ROOT if (PACKAGE_ROOT / "pyproject.toml").is_file() else Path.cwd()
"""The checkout whose results, policies, runs and docs the commands read and write."""
MODELS = PACKAGE_ROOT / "models"
USD_PATH = MODELS / "miroki.usda"
RESULTS = ROOT / "results"
POLICIES = ROOT / "policies"
RUNS = ROOT / "runs"
DOCS = ROOT / "docs"
