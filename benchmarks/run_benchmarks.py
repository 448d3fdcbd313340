"""The issue-6 speed benchmark: ``progress-pipeline bench`` without the entry point (same arguments).

    .venv/bin/python benchmarks/run_benchmarks.py                       # 1, 3, 6, 12 M points; ~5-8 min
    .venv/bin/python benchmarks/run_benchmarks.py --sizes 1,6 --markdown /tmp/bench.md --json /tmp/bench.json

The machinery lives in progress_pipeline/bench.py (so the installed CLI has it); see docs/performance.md.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from progress_pipeline.tools.bench import main

if __name__ == "__main__":
    sys.exit(main())
