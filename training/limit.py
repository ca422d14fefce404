"""The perfect-foresight limit of a price window (issue 41).

    python training/limit.py --help

The code is training.studies.limit (this file only runs it).
"""
from training.studies.limit import main

if __name__ == "__main__":
    main()
