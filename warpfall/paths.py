"""Where the repository keeps things: the model, results, policies, runs and docs.

Every default path of the CLIs is built here, so that a checkout can be read from one place.
"""

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MODELS = ROOT / "models"
USD_PATH = MODELS / "miroki.usda"
RESULTS = ROOT / "results"
POLICIES = ROOT / "policies"
RUNS = ROOT / "runs"
DOCS = ROOT / "docs"
