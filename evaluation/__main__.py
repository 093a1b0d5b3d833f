"""``python -m evaluation``: the experiments, the seeds study, planning, reports (:mod:`evaluation.cli`)."""

import sys

from evaluation.cli import main

if __name__ == "__main__":
    sys.exit(main())
