"""``python -m orchestration.analysis.observability``."""

import sys

from orchestration.analysis.observability.cli import main

sys.exit(main())
