"""``python -m evaluation``: the experiments, the seeds study, planning, reports (:mod:`evaluation.cli`)."""

import sys

from evaluation.cli import main

if __name__ == "__main__":
    from push_envs.processes import interrupt_on_sigterm

    interrupt_on_sigterm()  # a killed run stops as Ctrl-C stops it, its workers too
    sys.exit(main())
