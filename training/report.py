"""Table 1 from evaluated runs and sweeps.

    python training/report.py --help

The code is training.reporting.report (this file only runs it).
"""
from training.reporting.report import main

if __name__ == "__main__":
    main()
